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
#include "synth/renderer.h"
#include "synth/scene.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/progress.h"

namespace fs = std::filesystem;
using namespace rgm;

namespace {

constexpr double kStep = 0.5;  // street length between photographs of one lap

// The street along x from -8 to length + 8, facades at z = -6 and z = +6 (6 high), world up -y.
Scene Street(double length, uint32_t seed) {
  std::mt19937 rng(seed);
  Scene scene;
  const int textures = 40;
  for (int i = 0; i < textures; ++i) scene.textures.push_back(ProceduralTexture(rng, 512));
  const double segment = 5.0;
  int t = 0;
  for (double x = -8; x < length + 8; x += segment, ++t) {
    scene.quads.push_back({{x, 1, -6}, {segment, 0, 0}, {0, 0, 12}, t % textures, 2, 4});             // floor
    scene.quads.push_back({{x, -5, 6}, {segment, 0, 0}, {0, 6, 0}, (t + 13) % textures, 1.5, 1.5});   // facade
    scene.quads.push_back({{x, -5, -6}, {segment, 0, 0}, {0, 6, 0}, (t + 27) % textures, 1.5, 1.5});  // other facade
  }
  // Boxes along the facade both laps face, and a few in the road.
  std::uniform_real_distribution<double> size(0.3, 0.9), turn(0, M_PI), jitter(-0.8, 0.8);
  for (double x = 0; x < length; x += 3.0) {
    const Eigen::Vector3d half(size(rng), size(rng), size(rng));
    scene.AddBox({x + jitter(rng), 1 - half.y(), 4.2 + 0.5 * jitter(rng)}, half,
                 Eigen::AngleAxisd(turn(rng), Eigen::Vector3d::UnitY()).toRotationMatrix(),
                 static_cast<int>(rng() % textures));
  }
  return scene;
}

// The street's cameras: out along +x at z = -3, eye 1.6 high; back along -x
// at z = -1, eye 2.4 high, half a step shifted. Both look at the facade
// z = +6, turned 25 degrees the way they walk.
std::vector<PinholeCamera> StreetCameras(int n, int width, int height) {
  const int first_lap = (n + 1) / 2;
  const double focal = 0.8 * std::max(width, height);
  std::vector<PinholeCamera> cameras;
  for (int i = 0; i < n; ++i) {
    const bool back = i >= first_lap;
    const int k = back ? i - first_lap : i;
    const double x = back ? kStep * (n - first_lap - 1 - k) + 0.5 * kStep : kStep * k;
    const Eigen::Vector3d centre(x, 1 - (back ? 2.4 : 1.6), back ? -1.0 : -3.0);
    const double yaw = (back ? -25.0 : 25.0) * M_PI / 180;
    const Eigen::Vector3d target = centre + Eigen::Vector3d(std::sin(yaw), 0.15, std::cos(yaw));
    cameras.push_back(PinholeCamera::LookAt(centre, target, 0.02 * std::sin(0.7 * i), width, height, focal));
  }
  return cameras;
}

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
    WriteCollection(out, Street(kStep * ((n + 1) / 2), seed), StreetCameras(n, width, height));
  }
  return 0;
}
