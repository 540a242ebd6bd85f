// Rotation averaging over a view graph: two starts, the maximum spanning
// tree of the pairs' inlier counts (GLOMAP's) and a weighted chordal
// (linear) solution reweighted to resist outliers, each refined by robust
// least squares with Ceres on the angle-axis residual of every edge.
#pragma once

#include <Eigen/Core>
#include <map>

#include "global/view_graph.h"

namespace rgm {

struct RotationAveragingOptions {
  int irls_iterations = 5;         // reweighting rounds of the chordal initialisation
  double loss_scale_deg = 2.0;     // Cauchy loss scale of the refinement
  int max_num_iterations = 100;    // Ceres iterations
  bool refine = true;              // run the Ceres refinement
  bool spanning_tree_start = true; // also refine from the maximum spanning tree of the inlier counts, and prefer it
  double chordal_support_ratio = 1.5;  // unless the chordal start's edges within 5 deg hold this many times its inliers
  void Check() const;  // --PoseGraph.rotation_loss_scale_deg named; the rest RGM_CHECK
};

// cam_from_world rotations of the images of a connected graph; the image
// with most edges is the identity.
std::map<int64_t, Eigen::Matrix3d> AverageRotations(const ViewGraph& graph, const RotationAveragingOptions& options);

// Angle between an edge's relative rotation and the one implied by the
// absolute rotations, degrees.
double EdgeRotationErrorDeg(const ViewGraphEdge& edge, const std::map<int64_t, Eigen::Matrix3d>& rotations);

}  // namespace rgm
