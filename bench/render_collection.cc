// rgm_render_collection OUT N [WIDTH HEIGHT SEED [street|courtyard]]: a
// rendered collection. `street` (the default), for the scaling benchmark
// (scripts/scale_benchmark.sh): N photographs taken
// along a street with textured facades, a floor and boxes (procedural
// textures), walking down it and back on the other side of the road, both
// laps facing the same facade, so that the way back sees again what the way
// out saw (loops). The street grows with N and the spacing between
// photographs stays the same: a larger job, not a denser one. Writes
// `courtyard` (synth/courtyard.h), for the global path: N photographs in
// equal wide steps round a loop inside a yard whose four walls carry the same
// facade. Writes OUT/images/NNNN.png and the true cameras as a COLMAP text
// model in OUT/gt. A benchmark input, not a test.
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "sfm/model_io.h"
#include "synth/courtyard.h"
#include "synth/street.h"
#include "synth/renderer.h"
#include "synth/scene.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/progress.h"

namespace fs = std::filesystem;
using namespace rgm;

namespace {

// Renders every camera into OUT/images and writes their true poses (one
// PINHOLE camera) to OUT/gt.
void WriteCollection(const fs::path& out, const Scene& scene, const std::vector<PinholeCamera>& cameras) {
  fs::create_directories(out / "images");
  fs::create_directories(out / "gt");
  Model gt;
  Camera cam;
  cam.camera_id = 1;
  cam.model_id = static_cast<int>(CameraModelId::kPinhole);
  cam.width = cameras.front().width;
  cam.height = cameras.front().height;
  gt.cameras[1] = cam;
  ProgressBar bar("rendering", static_cast<int64_t>(cameras.size()), "images");
  for (size_t i = 0; i < cameras.size(); ++i) {
    const PinholeCamera& c = cameras[i];
    gt.cameras[1].params = {c.fx, c.fy, c.cx + 0.5, c.cy + 0.5};  // COLMAP's pixel convention
    const RenderResult r = Render(scene, c);
    cv::Mat bgr;
    cv::cvtColor(r.image, bgr, cv::COLOR_RGB2BGR);
    char name[32];
    std::snprintf(name, sizeof(name), "%04zu.png", i);
    WriteImage((out / "images" / name).string(), bgr);
    ModelImage im;
    im.image_id = static_cast<int64_t>(i) + 1;
    im.camera_id = 1;
    im.name = name;
    const Eigen::Quaterniond q(c.R);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = c.t;
    gt.images[im.image_id] = im;
    bar.Advance();
  }
  bar.Finish();
  WriteTextModel(gt, (out / "gt").string());
  LOG_INFO << "wrote " << cameras.size() << " images and their cameras to " << out.string();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: rgm_render_collection OUT N [WIDTH HEIGHT SEED [street|courtyard]]\n");
    return 1;
  }
  const fs::path out = argv[1];
  const int n = std::atoi(argv[2]);
  const int width = argc > 3 ? std::atoi(argv[3]) : 640, height = argc > 4 ? std::atoi(argv[4]) : 480;
  const uint32_t seed = argc > 5 ? static_cast<uint32_t>(std::atoi(argv[5])) : 7;
  const std::string kind = argc > 6 ? argv[6] : "street";
  if (n < 4 || width < 64 || height < 64 || (kind != "street" && kind != "courtyard")) {
    std::fprintf(stderr, "rgm_render_collection: N at least 4, sizes at least 64, street or courtyard\n");
    return 1;
  }
  if (kind == "courtyard") {
    WriteCollection(out, CourtyardScene(seed), CourtyardCameras(n, width, height, seed));
  } else {
    WriteCollection(out, StreetScene(kStreetStep * ((n + 1) / 2), seed), StreetCameras(n, width, height));
  }
  return 0;
}
