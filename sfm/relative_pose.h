// The relative pose cam2_from_cam1 implied by a verified two-view geometry:
// from E (or E = K2^T F K1 for uncalibrated pairs) by cheirality of the
// inliers, or from the decomposition of H for planar and panoramic pairs.
// Shared by geometric verification and the pose graph.
#pragma once

#include <Eigen/Core>

#include "db/camera_models.h"
#include "db/database.h"

namespace rgm {

struct RelativePoseResult {
  bool success = false;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // cam2_from_cam1
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // unit direction; zero for a pure rotation
  int config = kUndefined;                          // the geometry's config, PLANAR_OR_PANORAMIC resolved
  int num_in_front = 0;                             // inliers triangulated in front of both cameras
};

// Normalised-plane points of the inlier matches.
void NormalisedInliers(const Camera& camera1, const Keypoints& keypoints1, const Camera& camera2,
                       const Keypoints& keypoints2, const FeatureMatches& matches, std::vector<Eigen::Vector2d>* x1,
                       std::vector<Eigen::Vector2d>* x2);

// The pose of `geometry` (config, E, F, H) with the given cameras; F is
// turned into E with the cameras' calibration matrices.
RelativePoseResult RelativePoseFromGeometry(const Camera& camera1, const Camera& camera2,
                                            const TwoViewGeometry& geometry, const std::vector<Eigen::Vector2d>& x1,
                                            const std::vector<Eigen::Vector2d>& x2);

// Robust relative pose from normalised correspondences: 5-point RANSAC with
// the threshold on the normalised plane (plain RANSAC as the LoFTR protocol,
// or OpenCV's USAC_ACCURATE with local optimisation), then cheirality.
RelativePoseResult EstimateRelativePose(const std::vector<Eigen::Vector2d>& x1, const std::vector<Eigen::Vector2d>& x2,
                                        double normalised_threshold, double confidence = 0.99999,
                                        int max_iterations = 10000, bool accurate = false);

}  // namespace rgm
