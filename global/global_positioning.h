// Global positioning of cameras and points together (GLOMAP's formulation,
// Pan et al., ECCV 2024): with the rotations known, every observation of a
// track gives the world direction of the ray from its camera's centre to the
// point, and the centres c and points X minimise
//     sum rho(|| ray - s (X - c) ||),   s >= 0 one scale per observation,
// the "baseline desensitised" cost of BATA (Zhuang et al., CVPR 2018): it is
// bounded by the ray's unit length, so a wrong track costs at most a
// constant, and it does not favour short or long rays. rho is a Huber loss.
// It replaces the edges' directions (two views, the weakest link) by the
// tracks' many views. Tracks come from the verified inliers of the view
// graph's edges, joined over images (union-find), those seen twice in one
// image dropped, and subsampled to a number per image, longest first.
#pragma once

#include <Eigen/Core>
#include <map>
#include <vector>

#include "global/view_graph.h"

namespace rgm {

// A track of the view graph: (image_id, keypoint index) observations.
using GraphTrack = std::vector<std::pair<int64_t, int>>;

// Joins the edges' inlier matches into tracks of at least `min_length`
// observations in distinct images.
std::vector<GraphTrack> BuildTracks(const ViewGraph& graph, int min_length);

struct GlobalPositioningOptions {
  int min_track_length = 3;           // observations in distinct images
  int max_tracks_per_image = 400;     // tracks kept while an image of theirs has fewer (longest first)
  double loss_scale = 0.1;            // Huber scale on the unit-ray residual
  int max_num_iterations = 200;
  // Ceres' relative cost change to stop at. On the rendered courtyard 1e-5
  // (GLOMAP's) stopped after 50-101 iterations, where the threads' order of
  // summation decided, and the model came out at AUC@5 96.1-97.8 from one
  // run to the next; 1e-7 took 130-138 and gave 97.7 in five of five.
  double function_tolerance = 1e-7;
  unsigned seed = 1;                  // the random start of centres and points
  void Check() const;  // --PoseGraph.max_tracks_per_image named; the rest RGM_CHECK
};

struct GlobalPositioningReport {
  int tracks_built = 0;         // before subsampling
  int tracks_used = 0;
  int observations = 0;
  int images_unconstrained = 0; // images seen by fewer than 2 of the tracks used: not positioned
  double final_cost = 0;
  int iterations = 0;
  double seconds = 0;
};

// One observation as the unit ray in its camera's frame.
struct RayObservation {
  int64_t image_id = -1;
  Eigen::Vector3d ray = Eigen::Vector3d::UnitZ();
};

// The solver on rays: `rotations` are cam_from_world; each entry of `tracks`
// is one point's observations. Returns the centres of the images seen by at
// least two tracks; `points` (if given) gets one position per track, in the
// same frame (arbitrary similarity).
std::map<int64_t, Eigen::Vector3d> PositionFromRays(const std::map<int64_t, Eigen::Matrix3d>& rotations,
                                                    const std::vector<std::vector<RayObservation>>& tracks,
                                                    const GlobalPositioningOptions& options,
                                                    std::vector<Eigen::Vector3d>* points = nullptr,
                                                    GlobalPositioningReport* report = nullptr);

// The same from a view graph whose edges carry their inliers: tracks built,
// subsampled and turned into rays with the graph's cameras and keypoints
// (ViewGraph::keypoints; nothing is read again). `tracks` and `points`
// (if given) get the tracks used, their observations in rotated images
// only, and one position each, in the centres' frame.
std::map<int64_t, Eigen::Vector3d> PositionCamerasAndPoints(const ViewGraph& graph,
                                                            const std::map<int64_t, Eigen::Matrix3d>& rotations,
                                                            const GlobalPositioningOptions& options,
                                                            GlobalPositioningReport* report = nullptr,
                                                            std::vector<GraphTrack>* tracks = nullptr,
                                                            std::vector<Eigen::Vector3d>* points = nullptr);

}  // namespace rgm
