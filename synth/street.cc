#include "synth/street.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

#include "synth/renderer.h"

namespace rgm {

Scene StreetScene(double length, uint32_t seed) {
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

std::vector<PinholeCamera> StreetCameras(int n, int width, int height) {
  const int first_lap = (n + 1) / 2;
  const double focal = 0.8 * std::max(width, height);
  std::vector<PinholeCamera> cameras;
  for (int i = 0; i < n; ++i) {
    const bool back = i >= first_lap;
    const int k = back ? i - first_lap : i;
    const double x = back ? kStreetStep * (n - first_lap - 1 - k) + 0.5 * kStreetStep : kStreetStep * k;
    const Eigen::Vector3d centre(x, 1 - (back ? 2.4 : 1.6), back ? -1.0 : -3.0);
    const double yaw = (back ? -25.0 : 25.0) * M_PI / 180;
    const Eigen::Vector3d target = centre + Eigen::Vector3d(std::sin(yaw), 0.15, std::cos(yaw));
    cameras.push_back(PinholeCamera::LookAt(centre, target, 0.02 * std::sin(0.7 * i), width, height, focal));
  }
  return cameras;
}

}  // namespace rgm
