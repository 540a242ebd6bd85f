#include "pipeline/reconstruction.h"

#include <filesystem>

#include "db/database.h"
#include "matcher/factory.h"
#include "sfm/colmap_runner.h"
#include "sfm/model_io.h"
#include "util/files.h"
#include "util/logging.h"
#include "util/profile.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

void Banner(int index, int total, const std::string& name) {
  LOG_INFO << "==> [" << index << "/" << total << "] " << name;
}

}  // namespace

void ReconstructionOptions::Check() const {
  if (!database_schema.empty()) ParseSchemaName(database_schema, "database_schema");
  reader.Check();
  matcher.Check();
  match.Check();
  verify.Check();
  report.Check();
  if (!skip_map) map.Check();  // finds colmap: fails before hours of matching
}

ReconstructionResult RunReconstruction(const ReconstructionOptions& given) {
  // colmap's version (the new database's schema) and its commands' option
  // names (the map stage), asked while the run starts and matches.
  if (!given.skip_map) PrefetchMapStageHelp(given.map);
  given.Check();
  ReconstructionOptions o = given;
  if (o.database_path.empty()) o.database_path = (fs::path(o.workspace_path) / "database.db").string();
  o.map.colmap.log_path = (fs::path(o.workspace_path) / "colmap.log").string();
  const FileLock workspace_lock = LockWorkspace(o.workspace_path);
  const FileLock database_lock = LockDatabase(o.database_path);
  ReconstructionResult r;
  Timer total, t;
  Database db(o.database_path, SchemaForNewDatabase(o.map.colmap, o.database_schema));
  if (!o.skip_map) RequireColmapReadsSchema(db, o.map.colmap);  // before hours of matching
  if (!o.skip_database) {
    Banner(1, 4, "database_creator");
    r.import = ImportImages(db, o.image_path, o.reader);
    LOG_INFO << db.NumImages() << " images, " << db.NumCameras() << " cameras";
    r.stage_seconds.emplace_back("database_creator", t.ElapsedSeconds());
  }
  if (!o.skip_match) {
    Banner(2, 4, "match");
    t.Restart();
    auto matcher = MakeMatcher(MatcherOptionsFor(o.match, o.matcher));
    r.match = RunMatchStage(db, o.image_path, *matcher, o.match);
    r.stage_seconds.emplace_back("match", t.ElapsedSeconds());
  }
  if (!o.skip_verify) {
    Banner(3, 4, "verify");
    t.Restart();
    r.verify = RunVerifyStage(db, o.verify);
    r.stage_seconds.emplace_back("verify", t.ElapsedSeconds());
  }
  if (!o.skip_map) {
    Banner(4, 4, "map");
    r.map = RunMapStage(o.database_path, o.image_path, o.workspace_path, o.map);
    r.stage_seconds.emplace_back("mapper", r.map.seconds_mapper);
    r.stage_seconds.emplace_back("bundle_adjuster", r.map.seconds_bundle_adjuster);
  }
  // Without the map stage the report describes the model already there, if any.
  const fs::path existing = fs::path(o.workspace_path) / "sparse" / "0";
  if (o.skip_map && fs::is_directory(existing)) {
    r.map.summary = Summarise(ReadModel(existing.string()));
    for (const auto& entry : fs::directory_iterator(existing.parent_path())) r.map.num_models += entry.is_directory();
  }
  r.images = db.NumImages();
  r.total_seconds = total.ElapsedSeconds();
  RunReport report;
  report.json().Add("image_path", o.image_path).Add("images", r.images).Add("map_skipped", o.skip_map);
  report.Model(r.map)
      .Matching(r.match, db.NumMatchedPairs(), db.NumVerifiedPairs())
      .Times(r.stage_seconds, r.total_seconds);
  r.report_path = report.Write(o.workspace_path);
  LOG_INFO << "where the time went:\n" << Profile::Global().Table(r.total_seconds);
  if (o.report_page) {
    // The run's result is complete by now: a page that cannot be made is a warning.
    ReportPageOptions page = o.report;
    page.workspace_path = o.workspace_path;
    page.database_path = o.database_path;
    page.image_path = o.image_path;
    try {
      Timer page_timer;
      r.page_path = WriteReportPage(page).path;
      LOG_INFO << "report page " << r.page_path << " (" << FormatDuration(page_timer.ElapsedSeconds()) << ")";
    } catch (const std::exception& e) {
      LOG_WARN << "the report page was not written: " << e.what();
    }
  }
  LOG_INFO << "done in " << FormatDuration(r.total_seconds) << ": " << r.map.summary.num_images << "/" << r.images
           << " images registered, " << r.map.summary.num_points << " points; report " << r.report_path;
  return r;
}

RunReport& RunReport::Model(const MapStats& map) {
  json_.Add("registered_images", map.summary.num_images)
      .Add("points", map.summary.num_points)
      .Add("mean_track_length", map.summary.mean_track_length)
      .Add("mean_reprojection_error", map.summary.mean_reprojection_error)
      .Add("models", map.num_models);
  const GrowthStats& g = map.growth;
  if (g.extended) {
    std::string left_out = "[";
    for (const std::string& name : g.not_registered) left_out += (left_out.size() > 1 ? ", " : "") + JsonString(name);
    left_out += "]";
    JsonObject growth;
    growth.Add("images_before", g.images_before)
        .Add("images_to_add", g.images_to_add)
        .Add("images_added", g.images_added)
        .AddJson("not_registered", left_out)
        .Add("observations_carried", g.carry.carried)
        .Add("observations_before", g.carry.observations)
        .Add("carry_mean_shift_px", g.carry.mean_shift_px)
        .Add("old_images_max_rotation_change_deg", g.old_poses.max_rotation_deg)
        .Add("old_images_median_rotation_change_deg", g.old_poses.median_rotation_deg)
        .Add("old_images_max_centre_change_share", g.old_poses.max_centre_share)
        .Add("old_images_median_centre_change_share", g.old_poses.median_centre_share);
    json_.Add("extended_model", growth);
  }
  return *this;
}

RunReport& RunReport::Matching(const MatchStats& match, int64_t matched_pairs, int64_t verified_pairs) {
  json_.Add("pairing", match.pairing)
      .Add("matched_pairs", matched_pairs)
      .Add("verified_pairs", verified_pairs)
      .Add("keypoints", match.keypoints)
      .Add("refinement_input", match.refinement_input)
      .Add("refinement_kept", match.refinement_kept)
      .Add("pairs_weak", static_cast<int64_t>(match.pairs_weak))
      .Add("pairs_aligned", static_cast<int64_t>(match.pairs_aligned))
      .Add("guided_matches", match.guided_verified)
      .Add("keypoints_adjusted", match.keypoints_moved)
      .Add("matches_dropped_after_adjustment", match.matches_rechecked_out);
  if (match.masked_out > 0) json_.Add("masked_out", match.masked_out);
  if (!match.weak_pairs.empty()) {
    // What alignment did with each weak pair, and what it cost.
    JsonObject weak;
    for (const WeakPairRecord& w : match.weak_pairs) {
      JsonObject pair;
      pair.Add("support", w.support)
          .Add("third_image_support", w.third_image_support)
          .Add("aligned_support", w.aligned_support)
          .Add("improved", w.improved)
          .Add("cached", w.cached)
          .Add("seconds", w.seconds);
      weak.Add(w.name1 + " - " + w.name2, pair);
    }
    json_.Add("weak_pairs", weak);
  }
  return *this;
}

RunReport& RunReport::GlobalMapper(const GlobalMapperResult& r, const GlobalMapperOptions& o) {
  const ViewGraphReport& v = r.view_graph;
  json_.Add("images", r.images_in_database)
      .Add("posed_images", r.initial.images.size())
      .Add("verified_pairs", v.pairs_read)
      .Add("edges_few_inliers", v.edges_few_inliers)
      .Add("edges_without_pose", v.edges_no_pose)
      .Add("edges_dropped_by_calibration", v.edges_calibration)
      .Add("edges_dropped_by_cycles", v.edges_cycles)
      .Add("edges_back_after_rotation_averaging", r.edges_triangle_rechecked)
      .Add("edges_dropped_after_rotation_averaging", r.edges_rotation_outliers)
      .Add("edges_rejected_by_positions", r.translation.edges_rejected)
      .Add("edges_used", r.edges_used);
  JsonObject focal;
  for (const auto& [camera_id, f] : v.self_calibrated) focal.Add(std::to_string(camera_id), f.second);
  json_.Add("calibrated_focal_lengths", focal)
      .Add("calibration_median_sampson_px", v.calibration.median_pair_error_px)
      .Add("positioning", ChoiceName(PositioningChoices(), o.positioning));
  if (o.positioning == Positioning::kJoint) {
    json_.Add("positioning_tracks", r.global_positioning.tracks_used)
        .Add("positioning_observations", r.global_positioning.observations);
  }
  if (o.bundle_adjust && o.positioning == Positioning::kJoint) {
    json_.Add("bundle_rounds", r.bundle.rounds)
        .Add("bundle_tracks", r.bundle.tracks_kept)
        .Add("bundle_observations", r.bundle.observations_kept)
        .Add("bundle_median_error_px", r.bundle.median_error_px_after);
  }
  if (!r.principal_points.empty()) {
    JsonObject pps;
    for (const auto& [camera_id, pp] : r.principal_points) {
      JsonObject one;
      one.Add("refined", pp.refined).Add("sigma_deg", pp.sigma_deg).Add("shift_deg", pp.shift_deg);
      pps.Add(std::to_string(camera_id), one);
    }
    json_.Add("principal_points", pps);
  }
  if (o.model_check.triangulation_max_error_px > 0 && r.model_check.pairs > 0) {
    std::string left_out = "[";
    for (const std::string& name : r.model_check.pairs_left_out_names) {
      left_out += (left_out.size() > 1 ? ", " : "") + JsonString(name);
    }
    json_.Add("model_check_inliers", r.model_check.inliers)
        .Add("model_check_inliers_left_out", r.model_check.inliers_left_out)
        .AddJson("model_check_pairs_left_out", left_out + "]");
  }
  json_.Add("seconds_averaging", r.seconds_averaging);
  JsonObject steps;
  for (const auto& [name, seconds] : r.step_seconds) steps.Add(name, seconds);
  json_.Add("step_seconds", steps);
  if (!r.ground_truth.empty()) {
    JsonObject rows;  // keyed "k. step", in order
    for (size_t k = 0; k < r.ground_truth.size(); ++k) {
      const ProbeRow& g = r.ground_truth[k];
      JsonObject row;
      if (g.edges >= 0) {
        row.Add("edges", g.edges).Add("edges_over_10deg", g.edges_over_10deg);
        if (g.worst_edge_inliers >= 0) row.Add("worst_edge_inliers", g.worst_edge_inliers).Add("worst_edge_error_deg", g.worst_edge_error_deg);
      }
      if (g.images >= 0) {
        row.Add("images", g.images)
            .Add("rotation_median_deg", g.rotation_median_deg)
            .Add("centre_median_share", g.centre_median_share)
            .Add("pair_auc5", g.pair_auc5);
      }
      row.Add("relative_rotation_median_deg", g.relative_rotation_median_deg)
          .Add("relative_rotation_p90_deg", g.relative_rotation_p90_deg);
      rows.Add(std::to_string(k + 1) + ". " + g.step, row);
    }
    json_.Add("ground_truth_steps", rows);
  }
  if (r.rounds > 0) {  // triangulated
    json_.Add("registered_images", r.summary.num_images)
        .Add("points", r.summary.num_points)
        .Add("mean_track_length", r.summary.mean_track_length)
        .Add("mean_reprojection_error", r.summary.mean_reprojection_error)
        .Add("triangulation_rounds", r.rounds)
        .Add("converged", r.converged)
        .Add("seconds_triangulation", r.seconds_triangulation)
        .Add("seconds_bundle_adjustment", r.seconds_bundle_adjustment);
  }
  return *this;
}

RunReport& RunReport::Times(const std::vector<std::pair<std::string, double>>& stage_seconds, double total_seconds) {
  JsonObject stages;
  for (const auto& [stage, seconds] : stage_seconds) {
    stages.Add(stage, seconds);
    Profile::Global().Add(stage, seconds);  // the parents of the sections
  }
  json_.Add("stage_seconds", stages).AddJson("profile", Profile::Global().Json()).Add("total_seconds", total_seconds);
  return *this;
}

std::string RunReport::Write(const std::string& folder) const {
  const std::string path = (fs::path(folder) / "report.json").string();
  WriteFileAtomically(path, json_.Document());
  return path;
}

}  // namespace rgm
