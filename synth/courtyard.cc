#include "synth/courtyard.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

#include "synth/random.h"

namespace rgm {
namespace {

// Two doors or signs of the wall's own just in front of it (its inner side).
void AddPanels(const Quad& wall, const CourtyardOptions& o, int first_texture, std::mt19937& rng, Scene* scene) {
  const double length = wall.edge_u.norm();
  const Eigen::Vector3d u = wall.edge_u.normalized(), v = wall.edge_v.normalized();
  const Eigen::Vector3d normal = u.cross(v).normalized();
  const Eigen::Vector3d to_centre = -(wall.origin + 0.5 * wall.edge_u + 0.5 * wall.edge_v);
  const Eigen::Vector3d inward = (normal.dot(to_centre) > 0 ? 0.05 : -0.05) * normal;
  for (int d = 0; d < std::min(o.panels_per_wall, 2); ++d) {
    const double w = Uniform(rng, 1.8, 3.2), h = Uniform(rng, 1.8, 2.8);
    const double along = Uniform(rng, 0.5, length - w - 0.5);
    const double up = d == 0 ? 0.0 : Uniform(rng, 2.5, o.wall_height - h - 0.3);  // a door, then a sign
    scene->quads.push_back({wall.origin + inward + along * u + up * v, w * u, h * v, first_texture + d, 1.0, 1.0});
  }
}

Quad Turned(const Quad& q, const Eigen::Matrix3d& R) { return {R * q.origin, R * q.edge_u, R * q.edge_v, q.texture, q.repeat_u, q.repeat_v}; }

}  // namespace

Eigen::Matrix3d CourtyardHalfTurn() { return Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix(); }

Scene CourtyardScene(uint32_t seed, const CourtyardOptions& o) {
  std::mt19937 rng(seed);
  Scene scene;
  for (int i = 0; i < 16; ++i) scene.textures.push_back(ProceduralTexture(rng, 512));
  const double hx = o.half_length, hz = o.half_width;
  // The facade at one scale on every wall: the long walls show it whole
  // (`facade_repeat` times), the short ones the share their length allows.
  const double per_metre = o.facade_repeat / (2 * hx);
  const Quad north{{-hx, 1, hz}, {2 * hx, 0, 0}, {0, -o.wall_height, 0}, 0, o.facade_repeat, 1.0};
  const Quad east{{hx, 1, hz}, {0, 0, -2 * hz}, {0, -o.wall_height, 0}, 0, per_metre * 2 * hz, 1.0};
  const Quad walls[4] = {north, east, Turned(north, CourtyardHalfTurn()), Turned(east, CourtyardHalfTurn())};
  for (int k = 0; k < 4; ++k) {
    scene.quads.push_back(walls[k]);
    AddPanels(walls[k], o, 8 + 2 * k, rng, &scene);
  }
  scene.quads.push_back({{-hx, 1, -hz}, {2 * hx, 0, 0}, {0, 0, 2 * hz}, 1, 3, 2});  // floor
  // A fountain off the centre (so the loop sees it from every side) and boxes along the walls.
  scene.AddBox({0.8, 0.4, -0.5}, {0.9, 0.6, 0.9}, Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY()).toRotationMatrix(), 2);
  for (int k = 0; k < 5; ++k) {
    const double a = 2 * M_PI * k / 5 + Uniform(rng, -0.3, 0.3);
    const Eigen::Vector3d half(Uniform(rng, 0.3, 0.7), Uniform(rng, 0.3, 0.8), Uniform(rng, 0.3, 0.7));
    scene.AddBox({(hx - 1.2) * std::cos(a), 1 - half.y(), (hz - 1.2) * std::sin(a)}, half,
                 Eigen::AngleAxisd(Uniform(rng, 0, M_PI), Eigen::Vector3d::UnitY()).toRotationMatrix(), 3 + k);
  }
  return scene;
}

std::vector<PinholeCamera> CourtyardCameras(int count, int width, int height, uint32_t seed,
                                            const CourtyardOptions& o) {
  std::mt19937 rng(seed + 1);
  std::vector<PinholeCamera> cameras;
  const double focal = 0.75 * std::max(width, height);
  for (int i = 0; i < count; ++i) {
    const double a = 2 * M_PI * i / count;
    const double r = o.loop_radius * (1 + 0.08 * Uniform(rng, -1, 1));
    const Eigen::Vector3d centre(r * std::sin(a), 1 - o.eye_height - 0.2 * Uniform(rng, -1, 1), -r * std::cos(a));
    // Across the yard: where the direction away from the camera meets the far wall, at its middle height.
    const Eigen::Vector2d away(-std::sin(a), std::cos(a));
    const double reach = std::min(o.half_length / std::max(1e-9, std::abs(away.x())),
                                  o.half_width / std::max(1e-9, std::abs(away.y())));
    const Eigen::Vector3d target(reach * away.x() + o.aim_jitter * Uniform(rng, -1, 1),
                                 1 - 0.45 * o.wall_height + 0.3 * Uniform(rng, -1, 1),
                                 reach * away.y() + o.aim_jitter * Uniform(rng, -1, 1));
    cameras.push_back(PinholeCamera::LookAt(centre, target, 0.02 * Uniform(rng, -1, 1), width, height, focal));
  }
  return cameras;
}

}  // namespace rgm
