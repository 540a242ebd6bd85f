// The global reconstruction path (GLOMAP's order), in numbered, timed steps:
//   1. view graph: the database's verified pairs, focal lengths calibrated
//      from them, relative poses recomputed;
//   2. triangle filter and the largest connected component;
//   3. rotation averaging, edges far from the averaged rotations dropped;
//   4. cameras and points positioned together (or centres alone);
//   5. rgm's own robust global bundle adjustment on those tracks
//      (global_bundle_adjustment.h) -> initial poses (g2o pose graph and
//      COLMAP text model);
//   6. optionally rounds of colmap point_triangulator + bundle_adjuster on
//      all of the database's matches until the poses stop changing.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "global/global_bundle_adjustment.h"
#include "global/global_positioning.h"
#include "global/model_check.h"
#include "global/ground_truth_probe.h"
#include "global/rotation_averaging.h"
#include "global/translation_averaging.h"
#include "global/view_graph.h"
#include "sfm/colmap_runner.h"
#include "sfm/model_io.h"
#include "util/options.h"

namespace rgm {

// How the camera centres are found once the rotations are known.
enum class Positioning {
  kJoint,    // cameras and points together from the tracks (global_positioning.h)
  kTranslationAveraging,  // camera centres alone from the edges' directions (translation_averaging.h)
};
const ChoiceTable<Positioning>& PositioningChoices();

struct GlobalMapperOptions {
  ViewGraphOptions view_graph;
  RotationAveragingOptions rotation;
  Positioning positioning = Positioning::kJoint;
  TranslationAveragingOptions translation;  // kTranslationAveraging
  GlobalPositioningOptions global_positioning;  // kJoint
  bool bundle_adjust = true;        // step 5 (kJoint): rgm's robust adjustment of the positioned cameras and points
  GlobalBundleOptions bundle;
  // Ground-truth cameras (a COLMAP model) to measure every step against, in
  // the log and report.json; a diagnostic that changes nothing ("": none).
  std::string ground_truth_path;
  double max_edge_rotation_error_deg = 5.0;  // edges this far from the averaged rotations are dropped
  // The triangle filter's drops checked again against the averaged
  // rotations: those within max_edge_rotation_error_deg come back, and the
  // rotations are averaged again. On a repeated facade the filter judges an
  // edge by its triangles alone, and a strong wrong edge (the 3072-px
  // rendered courtyard: 1423 inliers, 6 deg off in rotation, 68 in
  // direction) can make an image's right edges look the worse: there the
  // two right edges that tied image 0011 to the first block went, its
  // rotation came out 4 deg off, and the model was complete and wrong
  // (AUC@5 56.6). Back, they agree to 0.3-0.5 deg after the second
  // averaging, and the model is right (99.2). Of 350 databases of the
  // development and rendered scenes (rgm's and COLMAP's SIFT), 32 had an
  // edge to bring back, all rendered courtyards or the 100-image
  // collection; their AUC@5 changed by -0.2 to +0.4 but that one
  // (BENCHMARKS.md).
  bool recheck_triangle_drops = true;
  // Rounds of re-triangulation (from the adjusted poses, old points dropped,
  // COLMAP's filtering) + bundle adjustment (after centre-only positioning
  // the first with permissive thresholds), until the poses stop changing (median
  // rotation change and centre change, as a share of the scene, under the
  // tolerances) or this many rounds have run.
  // The centre tolerance 5e-4 (3e-4 until issue 47): on the 3072-px rendered
  // courtyard round 1 moved the centres 0.043 % of the scene and round 2,
  // 1.8 s of its 38 s, changed no AUC@5; the development scenes stop after
  // round 1 with either, and the other rendered scenes (courtyards of 19 and
  // 30 views, a street) kept their rounds and models (BENCHMARKS.md).
  int triangulation_rounds = 4;
  // The rotation tolerance 0.05 deg: with the check against the posed model
  // (model_check), fountain every 3rd's round 1 moved the
  // rotations 0.038 deg (the data changed: its widest pair left out) and its
  // round 2, 0.4 s of 4.9, moved nothing (1e-14 deg); the 30-view courtyard's
  // round 1 moved them 0.034 deg and its round 2 changed no AUC@5 (98.3); on
  // the other scenes round 1 moved them under 0.032 deg (BENCHMARKS.md).
  double converged_rotation_deg = 0.05;
  double converged_centre_share = 5e-4;
  // Models of at most this many images also triangulate the tracks of two
  // views, which colmap ignores by default (--Mapper.tri_ignore_two_view_tracks;
  // the user's setting wins). With anchored keypoints most inlier matches of
  // a small scene lie in such tracks: without them Herz-Jesus-P8 every 3rd's
  // 3 images kept 146 points of 1046 inliers, and float rounding in the
  // network alone moved its AUC@5 between 92.7 and 95.9; with them it stays
  // at 95.4-95.6, fountain every 3rd goes 93.3 -> 94.3-94.6 (its principal
  // point then pinned), P8 every 2nd 97.9 -> 97.5-97.7 (BENCHMARKS.md,
  // "Two-view tracks on small models"). Larger models keep colmap's default
  // for speed: there the tracks cost map time (+0.45 s on P25 every 3rd, +2.1
  // s on P25 every 2nd) for AUC@5 +0.2-0.3 on those scenes, +0.9-2.1 on the
  // rendered courtyards (--Mapper.tri_ignore_two_view_tracks 0 asks for
  // them). 0: never.
  int two_view_tracks_max_images = 5;
  ModelCheckOptions model_check;  // before the rounds (model_check.h)
  // Each bad value a UserError naming its --PoseGraph.* flag (the fields
  // that are not flags: RGM_CHECK); commands call it after parsing,
  // RunGlobalMapper again.
  void Check() const;
};

struct GlobalMapperResult {
  ViewGraphReport view_graph;
  int images_in_database = 0;
  int edges_used = 0;               // edges after every filter
  int edges_rotation_outliers = 0;  // dropped after rotation averaging
  int edges_triangle_rechecked = 0; // dropped by the triangle filter, back after rotation averaging
  TranslationAveragingReport translation;    // kTranslationAveraging
  GlobalPositioningReport global_positioning;  // kJoint
  GlobalBundleReport bundle;                   // step 5
  // Per camera, the principal point as the run decided on it (the first
  // adjustment that did: step 5 or a triangulation round; pinned or not).
  std::map<int64_t, GlobalBundleReport::PrincipalPoint> principal_points;
  ModelCheckReport model_check;                // before step 6
  int images_posed = 0;
  Model initial;                    // the initial poses, no points
  ModelSummary summary;             // after triangulation (when asked)
  int rounds = 0;                   // triangulation rounds run
  bool converged = false;           // stopped because the poses stopped changing
  double seconds_averaging = 0, seconds_triangulation = 0, seconds_bundle_adjustment = 0;
  std::vector<std::pair<std::string, double>> step_seconds;  // each numbered step, in order
  std::vector<ProbeRow> ground_truth;  // with ground_truth_path: each step measured
};

// Writes OUT/posegraph.g2o and OUT/initial/ (text model); given `triangulation`
// (how to run colmap; its --Mapper.* go to point_triangulator's last round),
// OUT/sparse/0 as well from rounds of point_triangulator + bundle_adjuster.
// `image_path` is needed only to triangulate.
GlobalMapperResult RunGlobalMapper(const std::string& database_path, const std::string& image_path,
                                   const std::string& output_path, const GlobalMapperOptions& options,
                                   const ColmapOptions* triangulation = nullptr);

// The poses of a view graph's images: cam_from_world rotations and centres.
struct GraphPoses {
  std::map<int64_t, Eigen::Matrix3d> rotations;
  std::map<int64_t, Eigen::Vector3d> centres;  // the images posed
};

// Steps 2-5 on a view graph in memory (images, cameras, keypoints, edges
// with their inliers), as RunGlobalMapper runs them after reading one: the
// graph is filtered and its cameras' focal lengths adjusted in place.
GraphPoses PoseViewGraph(ViewGraph* graph, const GlobalMapperOptions& options, GlobalMapperResult* result);

// Cameras and poses as a model (no points) from rotations and centres.
Model PosesToModel(const ViewGraph& graph, const std::map<int64_t, Eigen::Matrix3d>& rotations,
                   const std::map<int64_t, Eigen::Vector3d>& centres);

}  // namespace rgm
