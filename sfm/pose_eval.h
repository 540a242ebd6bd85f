// Relative-pose accuracy of a database's matches against ground-truth
// cameras, with the protocol of LoFTR / DKM (and the RGM paper): for every
// pair of ground-truth images, the essential matrix from the verified
// matches and the TRUE intrinsics by RANSAC at 0.5 px over the mean focal
// length, the pose by cheirality; error = max(rotation angle,
// translation-direction angle), the translation taken up to sign as LoFTR
// does. Pairs without verified matches (or images missing from the database)
// are failures.
#pragma once

#include "db/database.h"
#include "sfm/metrics.h"
#include "sfm/model_io.h"

namespace rgm {

struct DatabasePoseEvalOptions {
  double ransac_threshold = 0.5;  // pixels, divided by the pair's mean focal length
  double confidence = 0.99999;
  int min_num_matches = 5;
  bool verified = true;           // two_view_geometries' inliers; false: raw matches
  void Check() const;  // --ransac_threshold named; the rest RGM_CHECK
};

// Images are matched to the ground truth by name; keypoints are rescaled
// when the database's camera has another resolution than the true one.
std::vector<PairPoseError> EvaluateDatabasePoses(const Database& database, const Model& ground_truth,
                                                 const DatabasePoseEvalOptions& options);

}  // namespace rgm
