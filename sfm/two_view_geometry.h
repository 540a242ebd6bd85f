// Geometric verification of the matches of an image pair, following COLMAP
// 3.8's TwoViewGeometry: robust E (cameras with a prior focal length), F and
// H, the same configuration decisions (calibrated, uncalibrated, planar or
// panoramic, watermark, degenerate) and the inliers of the chosen model.
// Estimators: OpenCV's RANSAC (5-point E, 7-point F, 4-point H).
#pragma once

#include "db/camera_models.h"
#include "db/database.h"

namespace rgm {

struct TwoViewGeometryOptions {
  int min_num_inliers = 15;               // as COLMAP's SiftMatching.min_num_inliers
  double min_E_F_inlier_ratio = 0.95;     // E preferred when it explains this share of F's inliers
  double max_H_inlier_ratio = 0.8;        // above: planar or panoramic
  double watermark_min_inlier_ratio = 0.7;
  double watermark_border_size = 0.1;     // fraction of the image diagonal
  bool detect_watermark = true;
  double max_error = 4.0;                 // pixels
  double confidence = 0.999;
  int max_num_trials = 10000;
  double min_inlier_ratio = 0.25;         // prior on the inlier ratio: bounds the trials
  bool compute_relative_pose = true;      // qvec/tvec; resolves PLANAR_OR_PANORAMIC into 4 or 5

  // Each bad value a UserError naming its --SiftMatching.* flag (the fields
  // that are not flags: a programmer's error).
  void Check() const;
};

struct TwoViewGeometryStats {
  int num_matches = 0;
  int E_inliers = 0, F_inliers = 0, H_inliers = 0;
};

TwoViewGeometry EstimateTwoViewGeometry(const Camera& camera1, const Keypoints& keypoints1, const Camera& camera2,
                                        const Keypoints& keypoints2, const FeatureMatches& matches,
                                        const TwoViewGeometryOptions& options, TwoViewGeometryStats* stats = nullptr);

}  // namespace rgm
