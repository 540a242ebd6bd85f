// rgm_render_collection OUT N [WIDTH HEIGHT SEED]: a rendered collection for
// the scaling benchmark (scripts/scale_benchmark.sh): N photographs of one
// textured courtyard (walls, floor, boxes, procedural textures) taken on two
// laps around it at different heights and distances, so that the second lap
// sees again what the first saw (loops). Writes OUT/images/NNNN.png and the
// true cameras as a COLMAP text model in OUT/gt. A benchmark input, not a test.
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <random>

#include "sfm/model_io.h"
#include "synth/renderer.h"
#include "synth/scene.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/progress.h"

namespace fs = std::filesystem;
using namespace rgm;

namespace {

Scene Courtyard(uint32_t seed) {
  std::mt19937 rng(seed);
  Scene scene;
  const int textures = 24;
  for (int i = 0; i < textures; ++i) scene.textures.push_back(ProceduralTexture(rng, 512));
  // Floor at y = 1 and four walls, 20 x 20 units, 6 high (world up is -y).
  scene.quads.push_back({{-10, 1, -10}, {20, 0, 0}, {0, 0, 20}, 0, 5, 5});
  scene.quads.push_back({{-10, -5, 10}, {20, 0, 0}, {0, 6, 0}, 1, 4, 1.2});
  scene.quads.push_back({{-10, -5, -10}, {20, 0, 0}, {0, 6, 0}, 2, 4, 1.2});
  scene.quads.push_back({{-10, -5, -10}, {0, 0, 20}, {0, 6, 0}, 3, 4, 1.2});
  scene.quads.push_back({{10, -5, -10}, {0, 0, 20}, {0, 6, 0}, 4, 4, 1.2});
  // Boxes in the middle, each its own texture.
  std::uniform_real_distribution<double> pos(-3.5, 3.5), size(0.3, 1.1), turn(0, M_PI);
  for (int i = 0; i < 14; ++i) {
    const Eigen::Vector3d half(size(rng), size(rng), size(rng));
    scene.AddBox({pos(rng), 1 - half.y(), pos(rng)}, half,
                 Eigen::AngleAxisd(turn(rng), Eigen::Vector3d::UnitY()).toRotationMatrix(), 5 + i % (textures - 5));
  }
  return scene;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: rgm_render_collection OUT N [WIDTH HEIGHT SEED]\n");
    return 1;
  }
  const fs::path out = argv[1];
  const int n = std::atoi(argv[2]);
  const int width = argc > 3 ? std::atoi(argv[3]) : 640, height = argc > 4 ? std::atoi(argv[4]) : 480;
  const uint32_t seed = argc > 5 ? static_cast<uint32_t>(std::atoi(argv[5])) : 7;
  if (n < 4 || width < 64 || height < 64) {
    std::fprintf(stderr, "rgm_render_collection: N at least 4, sizes at least 64\n");
    return 1;
  }
  const Scene scene = Courtyard(seed);
  fs::create_directories(out / "images");
  fs::create_directories(out / "gt");
  Model gt;
  Camera cam;
  cam.camera_id = 1;
  cam.model_id = static_cast<int>(CameraModelId::kPinhole);
  cam.width = width;
  cam.height = height;
  const double focal = 0.8 * std::max(width, height);
  gt.cameras[1] = cam;
  ProgressBar bar("rendering", n, "images");
  const int first_lap = (n + 1) / 2;
  for (int i = 0; i < n; ++i) {
    // Lap 1: radius 7.5, eye height 1.6; lap 2: radius 5.5, eye height 2.6, half a step turned.
    const bool lap2 = i >= first_lap;
    const int k = lap2 ? i - first_lap : i, count = lap2 ? n - first_lap : first_lap;
    const double a = 2 * M_PI * (k + (lap2 ? 0.5 : 0.0)) / count;
    const double radius = lap2 ? 5.5 : 7.5, eye = lap2 ? 2.6 : 1.6;
    const Eigen::Vector3d centre(radius * std::sin(a), 1 - eye, -radius * std::cos(a));
    // Looking across the courtyard, a little to the side of its middle, so that walls and boxes are in view.
    const Eigen::Vector3d target(1.5 * std::cos(a), 0.2, 1.5 * std::sin(a));
    PinholeCamera c = PinholeCamera::LookAt(centre, target, 0.02 * std::sin(3 * a), width, height, focal);
    gt.cameras[1].params = {c.fx, c.fy, c.cx + 0.5, c.cy + 0.5};  // COLMAP's pixel convention
    const RenderResult r = Render(scene, c);
    cv::Mat bgr;
    cv::cvtColor(r.image, bgr, cv::COLOR_RGB2BGR);
    char name[32];
    std::snprintf(name, sizeof(name), "%04d.png", i);
    WriteImage((out / "images" / name).string(), bgr);
    ModelImage im;
    im.image_id = i + 1;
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
  LOG_INFO << "wrote " << n << " images and their cameras to " << out.string();
  return 0;
}
