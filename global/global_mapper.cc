#include "global/global_mapper.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <filesystem>
#include <memory>

#include "global/g2o_io.h"
#include "sfm/metrics.h"
#include "sfm/staged_folder.h"
#include "util/logging.h"
#include "util/profile.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

G2oGraph ToG2o(const ViewGraph& graph, const std::map<int64_t, Eigen::Matrix3d>& R,
               const std::map<int64_t, Eigen::Vector3d>& C) {
  G2oGraph g;
  for (const auto& [id, c] : C) g.vertices[id] = {Eigen::Quaterniond(R.at(id).transpose()), c};
  for (const auto& e : graph.edges) {
    if (!C.count(e.image_id1) || !C.count(e.image_id2)) continue;
    // cam1_from_cam2 = (R^T, -R^T t), the direction scaled by the averaged baseline.
    const double length = (C.at(e.image_id2) - C.at(e.image_id1)).norm();
    G2oEdge edge;
    edge.from = e.image_id1;
    edge.to = e.image_id2;
    edge.measurement.q = Eigen::Quaterniond(e.R.transpose());
    edge.measurement.p = -e.R.transpose() * e.t * length;
    // Information grows with the inliers; unknown translations get almost none.
    edge.information.setIdentity();
    edge.information *= e.num_inliers;
    if (!e.HasTranslation()) edge.information.topLeftCorner<3, 3>() *= 1e-6;
    g.edges.push_back(edge);
  }
  return g;
}

// Triangulation thresholds for the rounds before the last, when the poses
// are still the averaged ones; the user's options win.
std::map<std::string, std::string> PermissiveTriangulation(std::map<std::string, std::string> user) {
  const std::map<std::string, std::string> loose = {{"Mapper.tri_create_max_angle_error", "8"},
                                                    {"Mapper.tri_continue_max_angle_error", "8"},
                                                    {"Mapper.tri_merge_max_reproj_error", "16"},
                                                    {"Mapper.tri_complete_max_reproj_error", "16"},
                                                    {"Mapper.filter_max_reproj_error", "16"},
                                                    {"Mapper.tri_min_angle", "1"}};
  for (const auto& [k, v] : loose) user.emplace(k, v);
  return user;
}

// The numbered steps' banners and times, and the ground-truth probe when
// one was given.
class Steps {
 public:
  Steps(const GlobalMapperOptions& o, GlobalMapperResult* result) : result_(result) {
    if (!o.ground_truth_path.empty()) probe_ = std::make_unique<GroundTruthProbe>(o.ground_truth_path);
  }
  // The probe's rows into the result (before it is returned).
  void Finish() {
    if (probe_) result_->ground_truth = probe_->rows();
  }
  void Begin(const std::string& name) {
    name_ = std::to_string(result_->step_seconds.size() + 1) + ". " + name;
    LOG_INFO << "global path | " << name_;
    timer_.Restart();
  }
  void End() {
    const double s = timer_.ElapsedSeconds();
    result_->step_seconds.emplace_back(name_, s);
    Profile::Global().Add("mapper/" + name_, s);  // the map stage's sections in the run's profile
    LOG_INFO << "global path | " << name_ << ": " << s << " s";
  }
  GroundTruthProbe* probe() { return probe_.get(); }

 private:
  GlobalMapperResult* result_;
  std::unique_ptr<GroundTruthProbe> probe_;
  std::string name_;
  Timer timer_;
};

}  // namespace

const ChoiceTable<Positioning>& PositioningChoices() {
  static const ChoiceTable<Positioning> table = {{"joint", Positioning::kJoint},
                                                 {"centres", Positioning::kTranslationAveraging}};
  return table;
}

void GlobalMapperOptions::Check() const {
  view_graph.Check();
  rotation.Check();
  translation.Check();
  global_positioning.Check();
  bundle.Check();
  CheckOption(max_edge_rotation_error_deg > 0, "PoseGraph.max_edge_rotation_error_deg", max_edge_rotation_error_deg,
              "must be positive");
  CheckOption(triangulation_rounds >= 1, "PoseGraph.triangulation_rounds", triangulation_rounds, "must be at least 1");
  model_check.Check();
  CheckOption(converged_rotation_deg >= 0, "PoseGraph.converged_rotation_deg", converged_rotation_deg,
              "must not be negative");
  CheckOption(converged_centre_share >= 0, "PoseGraph.converged_centre_share", converged_centre_share,
              "must not be negative");
  CheckOption(two_view_tracks_max_images >= 0, "PoseGraph.two_view_tracks_max_images", two_view_tracks_max_images,
              "must not be negative");
}

Model PosesToModel(const ViewGraph& graph, const std::map<int64_t, Eigen::Matrix3d>& R,
                   const std::map<int64_t, Eigen::Vector3d>& C) {
  Model m;
  for (const auto& [id, c] : C) {
    const Image& image = graph.images.at(id);
    ModelImage im;
    im.image_id = id;
    im.camera_id = image.camera_id;
    im.name = image.name;
    const Eigen::Quaterniond q(R.at(id));
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = -R.at(id) * c;
    m.images[id] = im;
    m.cameras[image.camera_id] = graph.cameras.at(image.camera_id);
  }
  return m;
}

namespace {

// Step 1: the database's view graph, its focal lengths calibrated, each
// figure logged.
ViewGraph ReadCalibratedViewGraph(const std::string& database_path, const GlobalMapperOptions& o,
                                  GlobalMapperResult* result) {
  GlobalMapperResult& res = *result;
  ViewGraph graph;
  {
    Database db(database_path);
    res.images_in_database = static_cast<int>(db.NumImages());
    graph = ReadViewGraph(db, o.view_graph, &res.view_graph);
  }
  const ViewGraphReport& vr = res.view_graph;
  LOG_INFO << "view graph: " << res.images_in_database << " images, " << vr.pairs_read << " verified pairs; "
           << graph.edges.size() << " edges with a pose (" << vr.edges_few_inliers << " under "
           << o.view_graph.min_num_inliers << " inliers, " << vr.edges_no_pose << " without a pose)";
  std::map<int64_t, int> group_size;
  for (const auto& [camera_id, first] : graph.alike_cameras) ++group_size[first];
  for (const auto& [first, n] : group_size) {
    const Camera& c = graph.cameras.at(first);
    LOG_INFO << n << " cameras alike (" << CameraModelById(c.model_id).name << ", " << c.width << " x " << c.height
             << ", no prior focal length; camera " << first << " and " << n - 1
             << " more): calibrated and adjusted as one (--PoseGraph.share_alike_cameras 0: each alone)";
  }
  for (const auto& [camera_id, f] : vr.self_calibrated) {
    LOG_INFO << "camera " << camera_id << " has no prior focal length: calibrated f = " << f.second
             << " px from the view graph (database: " << f.first << " px)";
  }
  if (vr.calibration.pairs_used > 0) {
    LOG_INFO << "view-graph calibration: " << vr.calibration.pairs_used << " pairs, median Sampson distance "
             << vr.calibration.median_pair_error_px << " px, " << vr.edges_calibration << " pairs disagreeing (> "
             << o.view_graph.calibration.max_pair_error_px << " px) dropped, " << vr.calibration.iterations
             << " iterations, " << vr.calibration.seconds << " s";
  }
  for (int64_t camera_id : vr.calibration.cameras_not_accepted) {
    const ViewGraphCalibrationOptions& c = o.view_graph.calibration;
    LOG_WARN << "camera " << camera_id << ": the calibrated focal length left the accepted range (" << c.min_focal_ratio
             << "-" << c.max_focal_ratio << "x the larger image side, within " << c.max_focal_change
             << "x of the start or of the database's value); kept the start value";
  }
  return graph;
}

// Step 2: edges inconsistent in their rotation triangles dropped (into
// `dropped`), the largest connected component kept.
void FilterViewGraph(const std::string& database_path, const GlobalMapperOptions& o, ViewGraph* graph,
                     std::vector<ViewGraphEdge>* dropped, GlobalMapperResult* result) {
  ViewGraphReport& vr = result->view_graph;
  vr.edges_cycles = FilterByTriangles(graph, o.view_graph.max_cycle_error_deg, dropped);
  vr.images_outside = KeepLargestComponent(graph, false);
  LOG_INFO << "dropped " << vr.edges_cycles << " edges inconsistent in their rotation triangles (> "
           << o.view_graph.max_cycle_error_deg << " deg); " << vr.images_outside
           << " images outside the largest connected component";
  if (graph->images.size() < 2) RGM_USER_ERROR << database_path << ": the view graph has fewer than 2 connected images";
}

// Step 3: rotations averaged; the triangle filter's drops that agree with
// them back and the rotations averaged again (GlobalMapperOptions::
// recheck_triangle_drops); edges far from them dropped, and the images left
// without a translation edge.
std::map<int64_t, Eigen::Matrix3d> AverageAndFilterRotations(const GlobalMapperOptions& o, ViewGraph* graph,
                                                              std::vector<ViewGraphEdge>* triangle_drops,
                                                              GlobalMapperResult* result) {
  auto rotations = AverageRotations(*graph, o.rotation);
  if (o.recheck_triangle_drops && !triangle_drops->empty()) {
    std::vector<ViewGraphEdge> back;
    for (ViewGraphEdge& e : *triangle_drops) {
      if (rotations.count(e.image_id1) && rotations.count(e.image_id2) &&
          EdgeRotationErrorDeg(e, rotations) <= o.max_edge_rotation_error_deg) {
        back.push_back(std::move(e));
      }
    }
    result->edges_triangle_rechecked = static_cast<int>(back.size());
    if (!back.empty()) {
      // The first few named, as the model check names the pairs it leaves out.
      constexpr size_t kNamed = 5;
      std::string names;
      for (size_t k = 0; k < std::min(kNamed, back.size()); ++k) {
        names += (k ? ", " : "") + graph->images.at(back[k].image_id1).name + " - " +
                 graph->images.at(back[k].image_id2).name;
      }
      if (back.size() > kNamed) names += " and " + std::to_string(back.size() - kNamed) + " more";
      for (ViewGraphEdge& e : back) graph->edges.push_back(std::move(e));
      std::stable_sort(graph->edges.begin(), graph->edges.end(), [](const ViewGraphEdge& a, const ViewGraphEdge& b) {
        return std::make_pair(a.image_id1, a.image_id2) < std::make_pair(b.image_id1, b.image_id2);
      });
      LOG_INFO << back.size() << " edges the triangle filter dropped agree with the averaged rotations within "
               << o.max_edge_rotation_error_deg << " deg and are back (" << names
               << "); rotations averaged again (--PoseGraph.recheck_triangle_drops 0: not)";
      rotations = AverageRotations(*graph, o.rotation);
    }
  }
  result->edges_rotation_outliers = KeepEdges(&graph->edges, [&](size_t k) {
    return EdgeRotationErrorDeg(graph->edges[k], rotations) <= o.max_edge_rotation_error_deg;
  });
  const int outside = KeepLargestComponent(graph, true);
  LOG_INFO << "rotations averaged over " << graph->edges.size() << " edges; " << result->edges_rotation_outliers
           << " edges off by more than " << o.max_edge_rotation_error_deg << " deg dropped; " << outside
           << " images left without translation constraints";
  for (auto it = rotations.begin(); it != rotations.end();) {
    it = graph->images.count(it->first) ? std::next(it) : rotations.erase(it);
  }
  return rotations;
}

// Steps 4 and 5: the centres (and, positioned jointly, the points, then
// adjusted together with the rotations and focal lengths).
std::map<int64_t, Eigen::Vector3d> PositionAndAdjust(const GlobalMapperOptions& o, ViewGraph* graph,
                                                     std::map<int64_t, Eigen::Matrix3d>* rotations, Steps* steps,
                                                     GlobalMapperResult* result) {
  GlobalMapperResult& res = *result;
  std::map<int64_t, Eigen::Vector3d> centres;
  steps->Begin(o.positioning == Positioning::kJoint ? "global positioning" : "translation averaging");
  if (o.positioning == Positioning::kTranslationAveraging) {
    centres = AverageTranslations(*graph, *rotations, o.translation, &res.translation);
    res.edges_used = res.translation.edges_used;
    LOG_INFO << "positions averaged over " << res.translation.edges_used << " edges ("
             << res.translation.edges_rejected << " rejected; " << res.translation.images_unconstrained
             << " images with under 2 translation edges left out)";
    steps->End();
    if (steps->probe()) steps->probe()->Poses("positions averaged", PosesToModel(*graph, *rotations, centres));
    return centres;
  }
  std::vector<GraphTrack> used;
  std::vector<Eigen::Vector3d> points;
  centres = PositionCamerasAndPoints(*graph, *rotations, o.global_positioning, &res.global_positioning, &used, &points);
  res.edges_used = static_cast<int>(graph->edges.size());
  const GlobalPositioningReport& g = res.global_positioning;
  LOG_INFO << "cameras and points positioned together: " << g.tracks_used << " of " << g.tracks_built
           << " tracks (" << g.observations << " observations), " << g.iterations << " iterations, " << g.seconds
           << " s; " << g.images_unconstrained << " images seen by under 2 tracks left out";
  steps->End();
  if (steps->probe()) steps->probe()->Poses("cameras and points positioned", PosesToModel(*graph, *rotations, centres));
  if (!o.bundle_adjust || centres.size() < 2 || !SupportsCameraModels(graph->cameras)) return centres;

  steps->Begin("global bundle adjustment");
  std::vector<BundleTrack> tracks;
  for (size_t k = 0; k < used.size(); ++k) {
    if (used[k].size() >= 2) tracks.push_back({std::move(used[k]), points[k], static_cast<int64_t>(k)});
  }
  res.bundle = AdjustGlobally(o.bundle, &tracks, rotations, &centres, graph);
  const GlobalBundleReport& b = res.bundle;
  LOG_INFO << "bundle adjusted in " << b.rounds << " rounds: " << b.tracks_kept << " of " << b.tracks_in << " tracks, "
           << b.observations_kept << " of " << b.observations_in << " observations kept (" << b.observations_angle_filtered
           << " off their ray by > " << o.bundle.max_angle_error_deg << " deg, " << b.observations_reprojection_filtered
           << " over the reprojection thresholds, " << b.tracks_angle_filtered << " tracks under "
           << o.bundle.min_triangulation_angle_deg << " deg); median reprojection error " << b.median_error_px_before
           << " -> " << b.median_error_px_after << " px";
  steps->End();
  if (steps->probe()) steps->probe()->Poses("bundle adjusted", PosesToModel(*graph, *rotations, centres));
  return centres;
}

// Steps 2-5 on the graph read.
GraphPoses PoseGraph(const std::string& source, const GlobalMapperOptions& given, ViewGraph* graph, Steps* steps,
                     GlobalMapperResult* res) {
  GlobalMapperOptions o = given;
  o.bundle.shared_intrinsics = graph->alike_cameras;
  steps->Begin("triangle filter");
  std::vector<ViewGraphEdge> triangle_drops;
  FilterViewGraph(source, o, graph, &triangle_drops, res);
  steps->End();
  if (steps->probe()) steps->probe()->Edges("after the triangle filter", *graph);
  steps->Begin("rotation averaging");
  GraphPoses poses;
  poses.rotations = AverageAndFilterRotations(o, graph, &triangle_drops, res);
  steps->End();
  if (steps->probe()) steps->probe()->Edges("after rotation averaging's edge filter", *graph);
  poses.centres = PositionAndAdjust(o, graph, &poses.rotations, steps, res);
  return poses;
}

// A model's poses and cameras without its points and observations.
Model PosesOnly(Model m) {
  m.points.clear();
  for (auto& [id, im] : m.images) {
    im.points2D.clear();
    im.point3D_ids.clear();
    im.num_points2D = im.num_points3D = 0;
  }
  return m;
}

// The principal points an adjustment decided on, for the run's later ones;
// each checked camera's first decision (or last undecided check) in `res`.
void NoteDecidedPrincipalPoints(const GlobalBundleReport& r, GlobalBundleOptions* o, GlobalMapperResult* res) {
  for (const auto& [camera_id, pp] : r.principal_points) {
    if (pp.decided) o->principal_point_decided[camera_id] = pp.refined;
    const auto it = res->principal_points.find(camera_id);
    if (it == res->principal_points.end() || !it->second.decided) res->principal_points[camera_id] = pp;
  }
}

// After colmap's triangulation, in place of its bundle adjustment (which has
// no robust loss): rgm's robust adjustment of the triangulated model, whose
// tracks include those of the database's wrong pairs, the observations it
// filters unlinked; written back over colmap's binary files.
// The cameras whose principal point it decided on go into `o` for the next
// rounds.
void AdjustRobustly(GlobalMapperOptions* options, int round, const fs::path& sparse, GlobalMapperResult* res) {
  GlobalMapperOptions& o = *options;
  Model model = ReadModel(sparse.string());
  const GlobalBundleReport r = AdjustModel(o.bundle, &model);
  NoteDecidedPrincipalPoints(r, &o.bundle, res);
  LOG_INFO << "round " << round << ": rgm's robust bundle adjustment: " << r.observations_kept << " of "
           << r.observations_in << " observations kept (" << r.observations_reprojection_filtered << " over "
           << o.bundle.max_reprojection_error_px << "-" << 3 * o.bundle.max_reprojection_error_px << " px, "
           << r.tracks_angle_filtered << " points under " << o.bundle.min_triangulation_angle_deg
           << " deg); median reprojection error " << r.median_error_px_before << " -> " << r.median_error_px_after
           << " px, " << r.seconds << " s";
  WriteBinaryModel(model, sparse.string());
}

// From the initial poses in `initial`: colmap point_triangulator and a
// bundle adjustment (rgm's robust one, or colmap's bundle_adjuster), round
// after round from the adjusted poses, until they
// stop changing (or the round limit); OUTPUT/sparse/0 swapped in at the end.
void TriangulateInRounds(const std::string& database_path, const std::string& image_path,
                         const std::string& output_path, const std::string& initial, const GlobalMapperOptions& o,
                         const ColmapOptions& colmap, GroundTruthProbe* probe, GlobalMapperResult* result) {
  GlobalMapperResult& res = *result;
  GlobalMapperOptions options = o;  // with the principal points decided on, round by round
  std::error_code ec;
  Timer timer;
  // A fresh output, built beside OUTPUT/sparse and swapped in only when
  // complete: a failed run leaves the model in use as it was.
  StagedFolder staged((fs::path(output_path) / "sparse").string());
  const fs::path sparse = fs::path(staged.path()) / "0";
  fs::create_directories(sparse);
  fs::path input = initial;
  Model previous = res.initial;
  // rgm's robust adjustment in each round, unless the cameras' model is one it
  // does not handle or the user asked for colmap's (--BundleAdjustment.*).
  const bool robust = o.bundle_adjust && colmap.ba_options.empty() && SupportsCameraModels(res.initial.cameras);
  LOG_INFO << "each round: colmap point_triangulator, then "
           << (robust ? "rgm's robust bundle adjustment" : "colmap bundle_adjuster");
  // A small model's tracks of two views too (GlobalMapperOptions::two_view_tracks_max_images).
  std::map<std::string, std::string> mapper_options = colmap.mapper_options;
  const int posed = static_cast<int>(res.initial.images.size());
  if (posed <= o.two_view_tracks_max_images &&
      mapper_options.emplace("Mapper.tri_ignore_two_view_tracks", "0").second) {
    LOG_INFO << "tracks of two views triangulated too: " << posed << " images (--PoseGraph.two_view_tracks_max_images "
             << o.two_view_tracks_max_images << ")";
  }
  for (int round = 1; round <= o.triangulation_rounds; ++round) {
    // Permissive thresholds first only after centre-only averaging: from
    // jointly positioned poses strict ones keep as much (measured on both
    // Strecha scenes, SIFT's and rgm's databases: the same AUC, and one round
    // fewer on Herz-Jesus).
    const bool permissive = round == 1 && o.triangulation_rounds > 1 && o.positioning == Positioning::kTranslationAveraging;
    if (round > 1) {
      // Re-triangulate from the adjusted poses, without the old points.
      const Model poses = PosesOnly(ReadModel(sparse.string()));
      input = fs::path(output_path) / "adjusted_poses";
      fs::remove_all(input, ec);
      WriteTextModel(poses, input.string());
    }
    timer.Restart();
    std::vector<std::string> args = {"--database_path", database_path, "--image_path",  image_path,
                                     "--input_path",    input.string(), "--output_path", sparse.string()};
    const auto extra = OptionArgs(permissive ? PermissiveTriangulation(mapper_options) : mapper_options);
    args.insert(args.end(), extra.begin(), extra.end());
    LOG_INFO << "round " << round << ": colmap point_triangulator" << (permissive ? " (permissive thresholds)" : "")
             << " (log: " << colmap.log_path << ")";
    RunColmap(colmap, "point_triangulator", args);
    res.seconds_triangulation += timer.ElapsedSeconds();
    timer.Restart();
    if (robust) {
      AdjustRobustly(&options, round, sparse, &res);
    } else {
      LOG_INFO << "round " << round << ": colmap bundle_adjuster";
      RunBundleAdjuster(colmap, sparse.string());
    }
    res.seconds_bundle_adjustment += timer.ElapsedSeconds();
    res.rounds = round;
    const Model now = ReadModel(sparse.string());
    const ModelSummary s = Summarise(now);
    // How far this round moved the poses (the previous round's as "truth").
    const AbsoluteErrors change = CompareToGroundTruth(now, previous);
    const double rotation = change.rotation_deg.empty() ? 0.0 : Median(change.rotation_deg);
    const double centre = change.centre_error.empty() || change.scene_size <= 0
                              ? 0.0 : Median(change.centre_error) / change.scene_size;
    LOG_INFO << "  " << s.num_images << " images, " << s.num_points << " points, mean track " << s.mean_track_length
             << ", mean reprojection error " << s.mean_reprojection_error << " px; poses moved by " << rotation
             << " deg and " << 100 * centre << " % of the scene (median)";
    if (probe) probe->Poses("round " + std::to_string(round) + " triangulated and adjusted", now);
    // Round 1 may end it too when the initial poses were bundle adjusted
    // already: on the development scenes and their thinned versions round 1
    // moves them 0.012-0.029 deg, and a second round changed no model AUC@5.
    const bool comparable = round > 1 || (o.bundle_adjust && o.positioning == Positioning::kJoint);
    if (!permissive && comparable && change.registered == static_cast<int>(previous.images.size()) &&
        rotation < o.converged_rotation_deg && centre < o.converged_centre_share) {
      res.converged = true;
      break;
    }
    previous = now;
  }
  LOG_INFO << (res.converged ? "the poses stopped changing after " : "stopped at the round limit after ")
           << res.rounds << " rounds";
  fs::remove_all(fs::path(output_path) / "adjusted_poses", ec);
  res.summary = Summarise(ReadModel(sparse.string()));
  staged.Commit();
}

}  // namespace

GraphPoses PoseViewGraph(ViewGraph* graph, const GlobalMapperOptions& o, GlobalMapperResult* result) {
  o.Check();
  Steps steps(o, result);
  GraphPoses poses = PoseGraph("the view graph", o, graph, &steps, result);
  steps.Finish();
  return poses;
}

GlobalMapperResult RunGlobalMapper(const std::string& database_path, const std::string& image_path,
                                   const std::string& output_path, const GlobalMapperOptions& o,
                                   const ColmapOptions* triangulation) {
  o.Check();
  std::error_code ec;
  RequireDatabase(database_path);
  if (triangulation) {
    if (!fs::is_directory(image_path, ec)) RGM_USER_ERROR << image_path << ": image folder does not exist";
    triangulation->Check("point_triangulator");
  }
  GlobalMapperResult res;
  Steps steps(o, &res);
  Timer timer;
  steps.Begin("view graph and calibration");
  ViewGraph graph = ReadCalibratedViewGraph(database_path, o, &res);
  steps.End();
  if (steps.probe()) steps.probe()->Edges("view graph, calibrated", graph);
  const GraphPoses poses = PoseGraph(database_path, o, &graph, &steps, &res);
  const auto& rotations = poses.rotations;
  const auto& centres = poses.centres;
  res.images_posed = static_cast<int>(centres.size());
  res.seconds_averaging = timer.ElapsedSeconds();
  LOG_INFO << centres.size() << " of " << res.images_in_database << " images posed in " << res.seconds_averaging
           << " s";

  fs::create_directories(output_path);
  res.initial = PosesToModel(graph, rotations, centres);
  const fs::path initial = fs::path(output_path) / "initial";
  WriteTextModel(res.initial, initial.string());
  WriteG2o(ToG2o(graph, rotations, centres), (fs::path(output_path) / "posegraph.g2o").string());
  LOG_INFO << "wrote " << (fs::path(output_path) / "posegraph.g2o").string() << " and the model " << initial.string();
  if (!triangulation) {
    steps.Finish();
    return res;
  }

  steps.Begin("rounds of triangulation (colmap) and bundle adjustment");
  // colmap triangulates from a copy with the pairs checked against the posed
  // model (model_check.h), removed after; the user's database is never changed.
  const CheckedDatabase checked(database_path, (fs::path(output_path) / "triangulation.db").string(), res.initial,
                                o.model_check, &res.model_check);
  GlobalMapperOptions tied = o;
  tied.bundle.shared_intrinsics = graph.alike_cameras;
  NoteDecidedPrincipalPoints(res.bundle, &tied.bundle, &res);
  TriangulateInRounds(checked.path(), image_path, output_path, initial.string(), tied, *triangulation,
                      steps.probe(), &res);
  steps.End();
  steps.Finish();
  return res;
}

}  // namespace rgm
