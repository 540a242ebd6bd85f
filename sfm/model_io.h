// COLMAP sparse models (cameras, images, points3D) in the text and binary
// formats of COLMAP 3.8 to 4.2 (the same files; 4.x adds rigs and frames): read, write, and summarise.
#pragma once

#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

#include "db/camera_models.h"

namespace rgm {

struct ModelImage {
  int64_t image_id = -1;
  int64_t camera_id = -1;
  std::string name;
  Eigen::Vector4d qvec = Eigen::Vector4d(1, 0, 0, 0);  // cam_from_world rotation (w, x, y, z)
  Eigen::Vector3d tvec = Eigen::Vector3d::Zero();      // cam_from_world translation
  int64_t num_points2D = 0;
  int64_t num_points3D = 0;  // observations with a 3D point
  // As read from a model: each keypoint's position and its point's id (-1: none).
  std::vector<Eigen::Vector2d> points2D;
  std::vector<int64_t> point3D_ids;

  Eigen::Matrix3d R() const;
  Eigen::Vector3d Center() const { return -R().transpose() * tvec; }
};

struct ModelPoint {
  int64_t point3D_id = -1;
  Eigen::Vector3d xyz;
  Eigen::Vector3i rgb = Eigen::Vector3i::Zero();
  double error = 0;
  int64_t track_length = 0;
  std::vector<std::pair<int64_t, int>> track;  // (image_id, point2D index), as read from a model
};

struct Model {
  std::map<int64_t, Camera> cameras;
  std::map<int64_t, ModelImage> images;  // registered images
  std::vector<ModelPoint> points;
};

// Reads cameras/images/points3D from `path`, binary (.bin) when present,
// else text (.txt); COLMAP 4's rigs and frames files beside them are not
// needed (its images file keeps each image's own pose). Throws UserError
// naming the missing or corrupt file.
Model ReadModel(const std::string& path);
// Writes the text format: each image's points2D and each point's track when
// the model has them (as one read from files does). Replaces the model in
// `path`, in either format, COLMAP 4's rigs and frames files included.
void WriteTextModel(const Model& model, const std::string& path);
// The same in COLMAP's binary format (cameras.bin, images.bin, points3D.bin).
void WriteBinaryModel(const Model& model, const std::string& path);

struct ModelSummary {
  int64_t num_images = 0;
  int64_t num_points = 0;
  double mean_track_length = 0;
  double mean_observations_per_image = 0;
  double mean_reprojection_error = 0;
};
ModelSummary Summarise(const Model& model);

// Per registered image: the mean distance in pixels between its observations
// and their points projected by its pose and camera (images without an
// observation left out). Needs a model read from files (points2D kept).
std::map<int64_t, double> ImageReprojectionErrors(const Model& model);

// The model folder under `sparse_path` (0, 1, ...) with the most images, or "".
std::string LargestModel(const std::string& sparse_path);

}  // namespace rgm
