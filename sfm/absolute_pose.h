// A camera's pose from 2D-3D correspondences (rgm localize): P3P RANSAC
// (OpenCV's, on the normalised plane), then a robust refinement of the pose
// by reprojection error (Ceres, Cauchy loss, as colmap refines a registered
// image). A camera whose focal length is unknown gets it estimated: RANSAC at
// each focal length of a geometric grid, the best refined with the pose and
// one radial distortion term, then RANSAC and refinement again at it.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "db/camera_models.h"

namespace rgm {

struct AbsolutePoseOptions {
  double max_error_px = 12.0;  // RANSAC inlier threshold (colmap's --Mapper.abs_pose_max_error)
  int min_inliers = 30;        // fewer: not posed (colmap's abs_pose_min_num_inliers)
  int max_trials = 10000;
  double confidence = 0.9999;
  // The focal grid of an unknown camera, in units of its longer side.
  double min_focal_factor = 0.4, max_focal_factor = 4.0;
  int focal_steps = 24;
  // Void: each bad value a UserError naming its --Localize.* flag.
  void Check() const;
};

struct AbsolutePose {
  bool posed = false;
  std::string why;  // when not posed
  Eigen::Vector4d qvec = Eigen::Vector4d(1, 0, 0, 0);  // cam_from_world (w, x, y, z)
  Eigen::Vector3d tvec = Eigen::Vector3d::Zero();
  Camera camera;                // with the estimated focal length (and distortion) where it was unknown
  int correspondences = 0;
  int inliers = 0;
  std::vector<char> inlier_mask;  // per correspondence
  double mean_error_px = 0;       // of the inliers
};

// `camera` gives the image size and model; with focal_known false its
// parameters are estimated (focal length; the first radial term where the
// model has one; the principal point stays at its value).
AbsolutePose EstimateAbsolutePose(const std::vector<Eigen::Vector2d>& points2D,
                                  const std::vector<Eigen::Vector3d>& points3D, const Camera& camera, bool focal_known,
                                  const AbsolutePoseOptions& options);

}  // namespace rgm
