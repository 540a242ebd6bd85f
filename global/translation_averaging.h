// Position averaging: camera centres from the relative translation
// directions of the view graph, in the LUD formulation (Ozyesil & Singer,
// CVPR 2015): min sum rho(|| c_j - c_i - d_ij v_ij ||) over centres c and
// edge scales d_ij >= 1, with v_ij the world direction from camera i to j.
// The bound d_ij >= 1 fixes the scale (as d_ij = 1 + s_ij^2), the root centre
// fixes the origin; rho is a robust pseudo-Huber loss. Solved with Ceres from
// a linear start (the cross-product constraints v_ij x (c_j - c_i) = 0,
// iteratively reweighted).
#pragma once

#include <Eigen/Core>
#include <map>

#include "global/view_graph.h"

namespace rgm {

struct TranslationAveragingOptions {
  double loss_scale = 0.1;         // pseudo-Huber scale, in units of the smallest edge length
  int max_num_iterations = 300;    // Ceres iterations
  double max_direction_error_deg = 10.0;  // after the solve, edges off by more are dropped and it solves again
  void Check() const;  // --PoseGraph.position_loss_scale, --PoseGraph.max_direction_error_deg named
};

struct TranslationAveragingReport {
  int edges_used = 0;
  int edges_rejected = 0;  // off by more than max_direction_error_deg in the first solve
  int images_unconstrained = 0;  // with fewer than two translation edges: not positioned
};

// World positions of the camera centres of a graph that is connected over
// edges with translations, from cam_from_world rotations. Cameras with fewer
// than two translation edges get no position.
std::map<int64_t, Eigen::Vector3d> AverageTranslations(const ViewGraph& graph,
                                                    const std::map<int64_t, Eigen::Matrix3d>& rotations,
                                                    const TranslationAveragingOptions& options,
                                                    TranslationAveragingReport* report = nullptr);

// World direction from camera 1's centre to camera 2's implied by an edge.
Eigen::Vector3d EdgeDirection(const ViewGraphEdge& edge, const std::map<int64_t, Eigen::Matrix3d>& rotations);

}  // namespace rgm
