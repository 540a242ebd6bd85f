#include "global/global_mapper.h"

#include <Eigen/Geometry>
#include <filesystem>

#include "global/g2o_io.h"
#include "sfm/metrics.h"
#include "sfm/staged_folder.h"
#include "util/logging.h"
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
  CheckOption(max_edge_rotation_error_deg > 0, "PoseGraph.max_edge_rotation_error_deg", max_edge_rotation_error_deg,
              "must be positive");
  CheckOption(triangulation_rounds >= 1, "PoseGraph.triangulation_rounds", triangulation_rounds, "must be at least 1");
  RGM_CHECK(converged_rotation_deg >= 0 && converged_centre_share >= 0) << "negative convergence tolerance";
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

// The database's view graph (calibrated, filtered by rotation triangles,
// its largest component), each step logged.
ViewGraph ReadFilteredViewGraph(const std::string& database_path, const GlobalMapperOptions& o, GlobalMapperResult* result) {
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
  for (const auto& [camera_id, f] : vr.self_calibrated) {
    LOG_INFO << "camera " << camera_id << " has no prior focal length: calibrated f = " << f.second
             << " px from the view graph (database: " << f.first << " px)";
  }
  if (vr.calibration.pairs_used > 0) {
    LOG_INFO << "view-graph calibration: " << vr.calibration.pairs_used << " pairs, median Sampson distance "
             << vr.calibration.median_pair_error_px << " px, " << vr.edges_calibration << " pairs disagreeing (> "
             << o.view_graph.calibration.max_pair_error_px << " px) dropped, " << vr.calibration.seconds << " s";
  }
  for (int64_t camera_id : vr.calibration.cameras_not_accepted) {
    LOG_WARN << "camera " << camera_id << ": the calibrated focal length left the accepted range; kept the start value";
  }
  res.view_graph.edges_cycles = FilterByTriangles(&graph, o.view_graph.max_cycle_error_deg);
  res.view_graph.images_outside = KeepLargestComponent(&graph, false);
  LOG_INFO << "dropped " << vr.edges_cycles << " edges inconsistent in their rotation triangles (> "
           << o.view_graph.max_cycle_error_deg << " deg); " << vr.images_outside
           << " images outside the largest connected component";
  if (graph.images.size() < 2) RGM_USER_ERROR << database_path << ": the view graph has fewer than 2 connected images";

  return graph;
}

// From the initial poses in `initial`: colmap point_triangulator and
// bundle_adjuster, round after round from the adjusted poses, until they
// stop changing (or the round limit); OUTPUT/sparse/0 swapped in at the end.
void TriangulateInRounds(const std::string& database_path, const std::string& image_path,
                         const std::string& output_path, const std::string& initial, const GlobalMapperOptions& o,
                         const ColmapOptions& colmap, GlobalMapperResult* result) {
  GlobalMapperResult& res = *result;
  std::error_code ec;
  Timer timer;
  // A fresh output, built beside OUTPUT/sparse and swapped in only when
  // complete: a failed run leaves the model in use as it was.
  StagedFolder staged((fs::path(output_path) / "sparse").string());
  const fs::path sparse = fs::path(staged.path()) / "0";
  fs::create_directories(sparse);
  fs::path input = initial;
  Model previous = res.initial;
  for (int round = 1; round <= o.triangulation_rounds; ++round) {
    // Permissive thresholds first only after centre-only averaging: from
    // jointly positioned poses strict ones keep as much (measured on both
    // Strecha scenes, SIFT's and rgm's databases: the same AUC, and one round
    // fewer on Herz-Jesus).
    const bool permissive = round == 1 && o.triangulation_rounds > 1 && o.positioning == Positioning::kTranslationAveraging;
    if (round > 1) {
      // Re-triangulate from the adjusted poses, without the old points.
      Model poses = ReadModel(sparse.string());
      poses.points.clear();
      input = fs::path(output_path) / "adjusted_poses";
      fs::remove_all(input, ec);
      WriteTextModel(poses, input.string());
    }
    timer.Restart();
    std::vector<std::string> args = {"--database_path", database_path, "--image_path",  image_path,
                                     "--input_path",    input.string(), "--output_path", sparse.string()};
    const auto extra =
        OptionArgs(permissive ? PermissiveTriangulation(colmap.mapper_options) : colmap.mapper_options);
    args.insert(args.end(), extra.begin(), extra.end());
    LOG_INFO << "round " << round << ": colmap point_triangulator" << (permissive ? " (permissive thresholds)" : "")
             << " (log: " << colmap.log_path << ")";
    RunColmap(colmap, "point_triangulator", args);
    res.seconds_triangulation += timer.ElapsedSeconds();
    timer.Restart();
    LOG_INFO << "round " << round << ": colmap bundle_adjuster";
    RunBundleAdjuster(colmap, sparse.string());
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
    if (!permissive && round > 1 && change.registered == static_cast<int>(previous.images.size()) &&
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
  Timer timer;
  ViewGraph graph = ReadFilteredViewGraph(database_path, o, &res);
  auto rotations = AverageRotations(graph, o.rotation);
  res.edges_rotation_outliers = KeepEdges(&graph.edges, [&](size_t k) {
    return EdgeRotationErrorDeg(graph.edges[k], rotations) <= o.max_edge_rotation_error_deg;
  });
  const int outside = KeepLargestComponent(&graph, true);
  LOG_INFO << "rotations averaged over " << graph.edges.size() << " edges; " << res.edges_rotation_outliers
           << " edges off by more than " << o.max_edge_rotation_error_deg << " deg dropped; " << outside
           << " images left without translation constraints";
  for (auto it = rotations.begin(); it != rotations.end();) {
    it = graph.images.count(it->first) ? std::next(it) : rotations.erase(it);
  }
  std::map<int64_t, Eigen::Vector3d> centres;
  if (o.positioning == Positioning::kTranslationAveraging) {
    centres = AverageTranslations(graph, rotations, o.translation, &res.translation);
    res.edges_used = res.translation.edges_used;
    LOG_INFO << "positions averaged over " << res.translation.edges_used << " edges ("
             << res.translation.edges_rejected << " rejected; " << res.translation.images_unconstrained
             << " images with under 2 translation edges left out)";
  } else {
    centres = PositionCamerasAndPoints(graph, rotations, o.global_positioning, &res.global_positioning);
    res.edges_used = static_cast<int>(graph.edges.size());
    const GlobalPositioningReport& g = res.global_positioning;
    LOG_INFO << "cameras and points positioned together: " << g.tracks_used << " of " << g.tracks_built
             << " tracks (" << g.observations << " observations), " << g.iterations << " iterations, "
             << g.seconds << " s; " << g.images_unconstrained << " images seen by under 2 tracks left out";
  }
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
  if (!triangulation) return res;

  TriangulateInRounds(database_path, image_path, output_path, initial.string(), o, *triangulation, &res);
  return res;
}

}  // namespace rgm
