// A model carried onto a database whose keypoints were written again: when a
// workspace grows, the match stage rewrites every image's keypoints (the new
// pairs add tracks, keypoint adjustment moves them by a fraction of a pixel),
// so the observations of the model already made no longer index the
// database's keypoints. colmap mapper --input_path needs them to: each
// observation is moved to the nearest new keypoint of its image.
#pragma once

#include <map>

#include "db/database.h"
#include "sfm/model_io.h"
#include "sfm/metrics.h"

namespace rgm {

struct CarryStats {
  int64_t observations = 0;  // of the old model's points
  int64_t carried = 0;       // found a keypoint within the radius
  int64_t points = 0;
  int64_t points_kept = 0;   // still seen by two images or more
  double mean_shift_px = 0;  // of the carried observations
};

// The model with each image's points2D replaced by `keypoints[image_id]` (all
// of them, in the database's order) and each observation moved to the
// nearest of them within max_shift_px (one observation per keypoint: the
// nearest wins). Points left with fewer than two observations are dropped.
// Images without an entry in `keypoints` keep no observation.
Model CarryOntoKeypoints(const Model& model, const std::map<int64_t, Keypoints>& keypoints, double max_shift_px,
                         CarryStats* stats = nullptr);

// How far the images two models share moved from one to the other, after
// the similarity that maps the first model's centres onto the second's.
struct PoseChange {
  int images = 0;
  double max_rotation_deg = 0, median_rotation_deg = 0;
  // Centre moves as a share of the scene: the diagonal of the bounding box of
  // the first model's centres.
  double max_centre_share = 0, median_centre_share = 0;
};
PoseChange ComparePoses(const Model& before, const Model& after);

}  // namespace rgm
