// rgm's own global bundle adjustment of the jointly positioned cameras and
// points, before colmap triangulates from all of the database's matches
// (GLOMAP's step 6, Pan et al., ECCV 2024): rounds of a robust (Huber)
// adjustment on the view graph's own tracks, first the positions alone with
// the averaged rotations held, then everything with the intrinsics, each
// round followed by dropping the observations whose reprojection error is
// above a threshold that tightens from round to round (3x, 2x, then 1x);
// then the tracks seen under too small an angle are dropped.
//
// Why it matters: positioning alone leaves the centres a few per cent of
// the scene off where views are far apart (the rays' directions are all it
// has), and colmap's point_triangulator + bundle_adjuster started from such
// poses triangulate wrong tracks of the database's wrong pairs (repeated
// facades) with its plain squared loss and converge slowly. Adjusted on
// the clean tracks with a robust loss, the poses are right before colmap
// sees the rest of the matches.
#pragma once

#include <Eigen/Core>
#include <map>
#include <vector>

#include "global/global_positioning.h"
#include "global/view_graph.h"
#include "sfm/model_io.h"

namespace rgm {

struct GlobalBundleOptions {
  int rounds = 3;                       // adjust-then-filter rounds (fewer when a round filters under 0.1 %)
  double loss_scale_px = 1.0;           // Huber scale of the reprojection residual
  double max_reprojection_error_px = 4.0;  // the last round's filter; earlier rounds 3x and 2x this
  double max_angle_error_deg = 2.0;     // before the first round: observations whose ray misses its point by more go
  double min_triangulation_angle_deg = 1.0;  // after the last round: tracks seen under a smaller angle go
  int min_track_length = 3;             // observations a track needs to stay in the adjustment
  bool refine_intrinsics = true;        // focal lengths and distortion, second stage of a round
  // The principal point of a camera seen by two or more images, decided
  // once per run, after the rounds of the first adjustment that can tell:
  // where the adjustment pins it, i.e. where the larger axis of its standard
  // deviation (the Gauss-Newton system with the points eliminated, scaled by
  // the residuals' own spread), as an angle at the focal length, is under
  // principal_point_max_sigma_deg (0: always held, as colmap's bundle
  // adjuster holds it by default), and where the system's step with it free
  // would move it at least principal_point_min_shift_deg, it is refined in
  // one more solve, and by the run's later adjustments in their rounds
  // (principal_point_decided); pinned but moving less, it is held for the
  // run. Measured on rgm's databases (BENCHMARKS.md, "the principal point"):
  //   - the Strecha scenes' camera has its principal point 8 px (0.35 deg)
  //     off the centre; held there, the translations absorb it (AUC@5 92-95
  //     on the development scenes of 4 or more images); they pin it to
  //     0.01-0.28 deg and the step moves it 0.33-0.64 deg; refined: AUC@5
  //     96.7-98.3;
  //   - the 3-image scenes pin it to 0.5-2.7 deg only: refined, it went
  //     20-40 px astray (AUC@5 -2 to -10);
  //   - rendered scenes, their principal point the centre, pin it to
  //     0.02-0.06 deg and the step moves it 0.01-0.10 deg; refined whatever
  //     the step, the 30-view courtyard's AUC@5 fell 98.3 -> 96.0.
  //   - a rendered 24-view street (a level line of cameras before a
  //     facade, the principal point the centre) pins it to 0.10 deg, but the
  //     step would move it 4.9 deg: its height trades against a common
  //     pitch of the cameras and the focal length. Refined, it went 122 px
  //     up and crept back to 6 px over the rounds, and the model was
  //     complete and wrong (AUC@5 52.9; held: 94.3). A step over
  //     principal_point_max_shift_deg (1.5, 2.3x the Strecha scenes' largest)
  //     holds it for the run.
  // Over 300 images the check is not made and the principal point is held.
  // A camera calibrated beforehand (--ImageReader.camera_params) is treated
  // alike: 0 holds its principal point.
  double principal_point_max_sigma_deg = 0.3;
  double principal_point_min_shift_deg = 0.2;
  double principal_point_max_shift_deg = 1.5;
  // Ceres' relative cost change to stop at in a solve that refines a
  // principal point: it moves along a shallow valley with the rotations, and
  // the first steps change the cost by less than the rounds' 1e-4.
  double principal_point_function_tolerance = 1e-5;
  // Not a flag: camera -> whether an earlier adjustment of the run decided to
  // refine its principal point (true) or to hold it (false); cameras absent
  // are decided by this one.
  std::map<int64_t, bool> principal_point_decided;
  int max_num_iterations = 100;         // per stage
  // Ceres' relative cost change to stop at: on freshly positioned points,
  // and on a model colmap triangulated from poses already adjusted, where
  // the cost creeps down over some 35 iterations after the poses have
  // settled (Herz-Jesus-P25: 1e-6 took 3.3 s, 1e-4 1.4 s; AUC@5 the same on
  // the nine development scenes and the courtyard to 0.1, P8 every 3rd 0.2
  // lower). On freshly positioned points the cost creeps too, so 1e-5: the
  // global bundle adjustment 0.37 s on Herz-Jesus-P25 every 3rd (1e-6: 0.53),
  // 0.88 s on the 3072-px courtyard (1.34), 7.4 s on the 100-image scaling
  // collection (10.2), the same AUC@5 on eleven scenes and that collection;
  // 1e-4 lowers P8 every 3rd's by 0.3.
  double function_tolerance = 1e-5;
  double triangulated_function_tolerance = 1e-4;
  // Not a flag: camera -> the camera whose intrinsics it takes in the
  // adjustment (ViewGraph::alike_cameras: look-alike cameras of one image
  // each adjusted as one; absent: its own).
  std::map<int64_t, int64_t> shared_intrinsics;
  // Each bad value a UserError naming its --PoseGraph.* flag.
  void Check() const;
};

struct GlobalBundleReport {
  int rounds = 0;
  int tracks_in = 0, tracks_kept = 0;
  int observations_in = 0, observations_kept = 0;
  int observations_angle_filtered = 0;     // before the first round
  int observations_reprojection_filtered = 0;
  int tracks_angle_filtered = 0;           // after the last round
  double median_error_px_before = 0, median_error_px_after = 0;  // reprojection error of the kept observations
  // Per camera checked for a principal point (principal_point_max_sigma_deg):
  // its standard deviation (infinite where the information is singular or
  // the problem too large to check), whether it was refined, and where it was
  // before and after.
  struct PrincipalPoint {
    double sigma_px = 0, sigma_deg = 0;  // the larger axis; as an angle at the focal length
    double shift_deg = 0;                // how far the Gauss-Newton step with it free moves it
    bool decided = false;                // pinned: refined or held for the rest of the run
    bool refined = false;
    Eigen::Vector2d before = Eigen::Vector2d::Zero(), after = Eigen::Vector2d::Zero();
  };
  std::map<int64_t, PrincipalPoint> principal_points;
  double seconds = 0;
};

// One point of the adjustment: its observations (image id, keypoint or
// point2D index) and position.
struct BundleTrack {
  GraphTrack observations;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  int64_t id = -1;  // the caller's (a model's point3D_id)
};

// What is adjusted, in place: poses (cam_from_world rotations, centres),
// the cameras' focal lengths, the tracks' points; observations that fail a
// filter leave their track, tracks left too short are removed. Images
// without a centre are not touched.
struct BundleProblem {
  std::map<int64_t, Eigen::Matrix3d> rotations;
  std::map<int64_t, Eigen::Vector3d> centres;
  std::map<int64_t, Camera> cameras;
  std::map<int64_t, int64_t> camera_of;                    // image -> camera
  std::map<int64_t, std::vector<Eigen::Vector2d>> pixels;  // image -> its keypoints (COLMAP pixels), by index
  std::vector<BundleTrack> tracks;
};

// Whether the adjustment handles every one of the cameras' models:
// SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV (others are left to
// colmap's adjustment).
bool SupportsCameraModels(const std::map<int64_t, Camera>& cameras);

// The rounds on a problem. `positioned`: the points are freshly positioned
// (global_positioning.h), not triangulated: the angle filter runs before the
// first round. Each round adjusts the positions with the rotations held,
// then everything (on Herz-Jesus-P25's triangulated model the full solve
// alone took 3x as long).
GlobalBundleReport AdjustGlobally(const GlobalBundleOptions& options, bool positioned, BundleProblem* problem);

// The same on a view graph's tracks, with its cameras and keypoints: the
// poses, the tracks' points and the graph's focal lengths adjusted.
GlobalBundleReport AdjustGlobally(const GlobalBundleOptions& options, std::vector<BundleTrack>* tracks,
                                  std::map<int64_t, Eigen::Matrix3d>* rotations,
                                  std::map<int64_t, Eigen::Vector3d>* centres, ViewGraph* graph);

// The same on a COLMAP model with its points (points2D and tracks, as a model
// read from files has them), its points triangulated (not `positioned`); the
// model's poses, intrinsics and points updated,
// filtered observations unlinked and emptied points removed.
GlobalBundleReport AdjustModel(const GlobalBundleOptions& options, Model* model);

}  // namespace rgm
