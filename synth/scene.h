// Synthetic 3D scenes of textured planar pieces (walls, a floor, boxes and
// free planes), and random generators for training and tests.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <random>
#include <vector>

#include "synth/camera.h"
#include "synth/photo_bank.h"

namespace rgm {

// A textured parallelogram: points origin + s * edge_u + t * edge_v for
// s, t in [0, 1]; the texture repeats `repeat` times along each edge.
struct Quad {
  Eigen::Vector3d origin;
  Eigen::Vector3d edge_u;
  Eigen::Vector3d edge_v;
  int texture = 0;
  double repeat_u = 1.0, repeat_v = 1.0;
};

struct Scene {
  std::vector<Quad> quads;
  std::vector<cv::Mat> textures;  // RGB8

  // Six faces of a box with centre, half sizes and rotation.
  void AddBox(const Eigen::Vector3d& centre, const Eigen::Vector3d& half_size, const Eigen::Matrix3d& rotation,
              int texture, double repeat = 1.0);
};

// A procedural texture (blobs, lines, rings and noise at several scales):
// textured enough to match, needing no photos.
cv::Mat ProceduralTexture(std::mt19937& rng, int size = 512);

struct SceneOptions {
  int min_objects = 4;
  int max_objects = 12;
  double room_half_size = 8.0;
};

// A room with textured walls and floor and random boxes and planes inside.
// Textures come from the photo bank, or are procedural when it is null.
Scene RandomScene(std::mt19937& rng, const PhotoBank* photos, const SceneOptions& options = {});

}  // namespace rgm
