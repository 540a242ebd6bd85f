// What the global bundle adjustment (global_bundle_adjustment.cc) and its
// principal-point decision (principal_point.cc) share: the parameters in
// Ceres' layout, the residual, which intrinsics a solve holds, and the solve.
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <set>
#include <vector>

#include "global/global_bundle_adjustment.h"

namespace rgm {
namespace bundle_internal {

// The adjustment's parameters, in Ceres' layout.
struct Parameters {
  std::map<int64_t, Eigen::Vector3d> angle_axis;     // per image
  std::map<int64_t, Eigen::Vector3d> centre;         // per image
  std::map<int64_t, std::vector<double>> intrinsics;  // per camera: its model's parameters
  std::map<int64_t, int> model_of;                    // camera -> model id
  std::map<int64_t, int64_t> camera_of;               // image -> camera
  std::map<uint64_t, Eigen::Vector2d> observed;       // (image, keypoint) -> pixel
};

// The key of an observation in Parameters::observed.
uint64_t Key(int64_t image_id, int point);

// Projected pixel - observed pixel, a residual of blocks (angle-axis,
// centre, point, the camera's parameters).
ceres::CostFunction* MakeResidual(int model_id, const Eigen::Vector2d& observed);

// The indices of a camera's parameters the adjustment holds.
std::vector<int> HeldIntrinsics(int model_id, int num_params, bool one_image, bool free_principal_point = false);

// One Ceres solve over every track; rotations and focal lengths held unless
// `full`; the principal points of the cameras in `free_principal_points`
// refined too (in the full solve).
void Solve(const GlobalBundleOptions& o, bool full, bool triangulated, Parameters* P, std::vector<BundleTrack>* tracks,
           const std::set<int64_t>& free_principal_points = {});

// principal_point.cc. The principal point a camera's parameters hold.
Eigen::Vector2d PrincipalPointOf(const Parameters& P, int64_t camera_id);

// After the rounds: the principal point of each camera no earlier adjustment
// decided on (options.principal_point_decided), checked, and refined in one
// more solve (with `free_before`) where the views pin it and freeing it
// would move it; each checked camera entered in the report.
void DecidePrincipalPoints(const GlobalBundleOptions& o, const std::set<int64_t>& free_before, Parameters* P,
                           std::vector<BundleTrack>* tracks, GlobalBundleReport* rep);

// Log lines: the principal points refined in the rounds as decided earlier
// in the run (where each started); each decision of `rep`, its `after`
// filled in from P.
void LogPrincipalPointsRefinedInRounds(const Parameters& P, const std::map<int64_t, Eigen::Vector2d>& start);
void NotePrincipalPoints(const GlobalBundleOptions& o, const Parameters& P, GlobalBundleReport* rep);

}  // namespace bundle_internal
}  // namespace rgm
