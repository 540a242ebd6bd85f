// View-graph calibration: the focal lengths of cameras without a prior,
// refined jointly from every verified pair that sees them.
//
// The fundamental matrices COLMAP stores are fitted at a 4 px threshold and
// each one alone pins the focal length badly (on fountain-P11's SIFT
// database single pairs give anything from 400 to 3900 px for the true 1380).
// So the refinement goes back to the inlier correspondences: one Ceres
// problem whose unknowns are the free focal lengths and one relative pose per
// pair, whose residuals are the Sampson distances in pixels of every inlier
// (a subsample per pair) under F = K2^-T [t]x R K1^-1, with a Cauchy loss.
// That is the maximum-likelihood version of "the focal length that makes the
// pairs' geometry essential"; it starts from the robust F-based estimate
// (SelfCalibrateFocal) or the database's value. Pairs whose inliers disagree
// with the calibrated cameras (median Sampson distance above a threshold)
// are reported so that the view graph drops them.
#pragma once

#include <Eigen/Core>
#include <map>
#include <vector>

#include "db/camera_models.h"

namespace rgm {

struct ViewGraphCalibrationOptions {
  int max_correspondences_per_pair = 300;  // inliers per pair in the problem (evenly subsampled)
  double loss_scale_px = 1.0;              // Cauchy scale on the Sampson distance
  double max_pair_error_px = 2.0;          // pairs whose median Sampson distance ends above are rejected
  double min_focal_ratio = 0.1, max_focal_ratio = 10.0;  // accepted f / max(width, height)
  // Accepted f / start f, either way. Cameras of one image each (rgm's
  // default) have nothing but other images' free focal lengths to hold them,
  // and on a narrow arc they drift together towards long focal lengths
  // (nearly affine views fit as well): 7 views of 320 x 240 went from 384 to
  // 1136-1882 px, after which no rotation triangle closed.
  double max_focal_change = 2.5;
  int max_num_iterations = 100;
  void Check() const;  // --PoseGraph.calibration_max_pair_error_px named; the rest RGM_CHECK
};

// One verified pair: its cameras and its inlier correspondences in pixels
// (COLMAP's convention, as the database's keypoints).
struct CalibrationPair {
  int64_t camera_id1 = -1, camera_id2 = -1;
  std::vector<Eigen::Vector2d> points1, points2;
};

struct ViewGraphCalibrationReport {
  int pairs_used = 0;                              // pairs in the problem
  std::vector<bool> pair_ok;                       // per input pair: consistent with the calibrated cameras
  int pairs_rejected = 0;                          // used, but off by more than max_pair_error_px
  std::map<int64_t, std::pair<double, double>> focal;  // camera_id -> (start, calibrated) for the free cameras
  std::vector<int64_t> cameras_not_accepted;       // converged outside the focal bounds or too far from the start: kept at the start value
  double median_pair_error_px = 0;                 // over the pairs kept, after calibration
  int iterations = 0;                              // Ceres iterations, both solves together
  double seconds = 0;
};

// Refines in `cameras` the focal length of every camera without a prior
// focal length that appears in `pairs` (start: the camera's current value).
// Cameras with a prior stay fixed but constrain the others. A result within
// max_focal_change of the start or of the camera's value in `database`
// (where given) is accepted: the start from the fundamental matrices can be
// far off (an 80-degree arc of 320 x 240 views: 95 px for the true 288,
// which the joint solve reached from it).
ViewGraphCalibrationReport CalibrateViewGraph(const std::vector<CalibrationPair>& pairs,
                                              std::map<int64_t, Camera>* cameras,
                                              const ViewGraphCalibrationOptions& options,
                                              const std::map<int64_t, double>& database = {});

}  // namespace rgm
