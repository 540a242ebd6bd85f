#include "tests/support/test_scene.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

namespace rgm {

Scene TestScene(uint32_t seed) {
  std::mt19937 rng(seed);
  Scene scene;
  for (int i = 0; i < 8; ++i) scene.textures.push_back(ProceduralTexture(rng, 512));
  // Floor at y = 1, a back wall and side walls, boxes around the origin.
  scene.quads.push_back({{-6, 1, -6}, {12, 0, 0}, {0, 0, 12}, 0, 3, 3});
  scene.quads.push_back({{-6, -4, 5}, {12, 0, 0}, {0, 5, 0}, 1, 3, 1.25});
  scene.quads.push_back({{-6, -4, -6}, {0, 0, 11}, {0, 5, 0}, 2, 3, 1.25});
  scene.quads.push_back({{6, -4, -6}, {0, 0, 11}, {0, 5, 0}, 3, 3, 1.25});
  scene.AddBox({0, 0.2, 0}, {0.8, 0.8, 0.8}, Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitY()).toRotationMatrix(), 4);
  scene.AddBox({-1.8, 0.5, 1.2}, {0.5, 0.5, 0.7}, Eigen::AngleAxisd(-0.3, Eigen::Vector3d::UnitY()).toRotationMatrix(), 5);
  scene.AddBox({1.7, 0.4, 0.9}, {0.6, 0.6, 0.4}, Eigen::AngleAxisd(0.9, Eigen::Vector3d::UnitY()).toRotationMatrix(), 6);
  scene.AddBox({0.6, -0.8, 1.8}, {0.4, 0.9, 0.4}, Eigen::Matrix3d::Identity(), 7);
  return scene;
}

std::vector<PinholeCamera> ArcCameras(int count, int width, int height, double radius, double arc_degrees,
                                      double height_above) {
  std::vector<PinholeCamera> cameras;
  const double focal = 0.9 * std::max(width, height);
  for (int i = 0; i < count; ++i) {
    const double a = (-arc_degrees / 2 + arc_degrees * i / std::max(1, count - 1)) * M_PI / 180.0;
    const Eigen::Vector3d centre(radius * std::sin(a), -height_above - 0.3 * std::sin(3.0 * a), -radius * std::cos(a));
    cameras.push_back(PinholeCamera::LookAt(centre, Eigen::Vector3d(0, 0.1, 0.6), 0.03 * std::sin(5.0 * a), width,
                                            height, focal));
  }
  return cameras;
}

}  // namespace rgm
