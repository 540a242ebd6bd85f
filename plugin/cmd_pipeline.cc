// database_creator, match, verify, map and reconstruct.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "matcher/dense_match_store.h"
#include "plugin/commands.h"
#include "plugin/option_groups.h"
#include "util/files.h"
#include "util/json.h"
#include "util/logging.h"
#include "util/profile.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

void Banner(int index, int total, const std::string& name) {
  LOG_INFO << "==> [" << index << "/" << total << "] " << name;
}

void RequireFolder(const std::string& path, const char* option) {
  std::error_code ec;
  if (path.empty()) RGM_USER_ERROR << "missing --" << option;
  if (!fs::is_directory(path, ec)) RGM_USER_ERROR << path << ": folder given by --" << option << " does not exist";
}

}  // namespace

int RunDatabaseCreator(int argc, char** argv) {
  std::string database_path, image_path;
  ImageReaderOptions reader;
  OptionParser p("rgm database_creator --database_path DB [--image_path IMAGES]\n\n"
                 "Creates a COLMAP 3.8 database (the same schema as colmap database_creator). With --image_path,\n"
                 "also adds the images and their cameras.");
  AddDatabasePath(p, &database_path);
  AddImagePath(p, &image_path, false, "folder of images to add (optional)");
  AddImageReaderOptions(p, &reader);
  if (!p.Parse(argc, argv)) return 0;
  CheckImageReaderOptions(reader);
  const FileLock lock = LockDatabase(database_path);
  Database db(database_path);
  if (!image_path.empty()) {
    const ImportStats s = ImportImages(db, image_path, reader);
    LOG_INFO << "images: " << s.images_added << " added, " << s.images_total - s.images_added << " already present; "
             << s.cameras_added << " cameras added (" << s.exif_focal << " with an EXIF focal length)";
  }
  LOG_INFO << database_path << ": " << db.NumCameras() << " cameras, " << db.NumImages() << " images";
  return 0;
}

namespace {

// rgm match and rgm merge_shards: the same options, the same stage.
int MatchCommand(int argc, char** argv, bool merge) {
  std::string database_path, image_path, shard_paths;
  DenseMatcherOptions matcher_options;
  MatchStageOptions o;
  OptionParser p(merge ? "rgm merge_shards --database_path DB --image_path IMAGES --shard_paths S0,S1,...|FOLDER "
                         "[the shards' matching options]\n\n"
                         "Checks that the shard files of `rgm match --Shard.index I --Shard.count N` share this run's\n"
                         "settings and pair list and cover it exactly once, then writes keypoints and matches in one\n"
                         "transaction: the database a single `rgm match` with the same options makes. The database\n"
                         "is left untouched when a shard is missing, doubled, incomplete or of other settings."
                       : "rgm match --database_path DB --image_path IMAGES [options]\n\n"
                         "Dense RGM matching of the image pairs, sparsified, merged into shared keypoints per image and\n"
                         "written as COLMAP keypoints and matches. Resumes from the pairs matched by an earlier run.\n"
                         "With --Shard.count N > 1 only shard --Shard.index of the pairs is matched, into its own file\n"
                         "(the database is only read); rgm merge_shards joins the shards.");
  AddDatabasePath(p, &database_path);
  AddImagePath(p, &image_path);
  p.Add("overwrite_keypoints", &o.overwrite_keypoints, "replace keypoints and matches already in the database");
  p.Add("cache_path", &o.cache_path, "file of raw per-pair matches (default: DB.rgm-cache)");
  std::string dense_store;
  if (merge) {
    p.AddRequired("shard_paths", &shard_paths, "comma-separated shard files, or a folder holding them (*.shard-*-of-*)");
  } else {
    p.Add("dense_store_path", &dense_store,
          "folder keeping every pair's dense match for reuse, tuning what follows the network (~5 MB a pair at "
          "the working size; full-resolution maps with sampled keypoints, ~40 MB at 1.5 Mpx)");
    p.Add("Shard.index", &o.shard_index, "this shard's index, 0 to --Shard.count - 1");
    p.Add("Shard.count", &o.shard_count, "shards the pair list is split into (1: no sharding)");
    p.Add("Shard.path", &o.shard_path, "the shard file (default: DB.shard-I-of-N)");
  }
  AddPairingOptions(p, &o.pairing);
  AddMatcherOptions(p, &matcher_options);
  AddSamplingOptions(p, &o.sampling);
  AddKeypointMergeOptions(p, &o.merge);
  AddKeypointOptions(p, &o);
  if (!p.Parse(argc, argv)) return 0;
  CheckPairingOptions(o.pairing);
  CheckMatcherOptions(matcher_options);
  CheckSamplingOptions(o.sampling);
  CheckKeypointMergeOptions(o.merge);
  CheckMatchStageOptions(o);
  CheckOption(o.shard_count >= 1, "Shard.count", o.shard_count, "must be at least 1");
  CheckOption(o.shard_index >= 0 && o.shard_index < o.shard_count, "Shard.index", o.shard_index,
              "must be in [0, --Shard.count)");
  RequireFolder(image_path, "image_path");
  RequireDatabase(database_path);
  if (merge) {
    std::error_code ec;
    if (fs::is_directory(shard_paths, ec)) {
      for (const auto& entry : fs::directory_iterator(shard_paths)) {
        const std::string name = entry.path().filename().string();
        if (entry.is_regular_file() && name.find(".shard-") != std::string::npos && name.find("-of-") != std::string::npos &&
            name.find(".lock") == std::string::npos) {
          o.merge_shard_paths.push_back(entry.path().string());
        }
      }
      std::sort(o.merge_shard_paths.begin(), o.merge_shard_paths.end());
      if (o.merge_shard_paths.empty()) RGM_USER_ERROR << shard_paths << ": holds no shard files (*.shard-*-of-*)";
    } else {
      std::stringstream list(shard_paths);
      for (std::string item; std::getline(list, item, ',');) {
        if (!item.empty()) o.merge_shard_paths.push_back(item);
      }
    }
  }
  // Shards only read the database (several run at once); each locks its file.
  const bool sharded = o.shard_count > 1;
  const std::string shard_file =
      o.shard_path.empty() ? DefaultShardPath(database_path, o.shard_index, o.shard_count) : o.shard_path;
  const FileLock lock = sharded ? FileLock(shard_file + ".lock", "the shard file " + shard_file)
                                : LockDatabase(database_path);
  Database db(database_path);
  std::vector<std::string> names;
  for (const Image& im : db.ReadAllImages()) names.push_back(im.name);
  if (o.pairing.mode != PairingMode::kRetrieval) MakePairs(names, o.pairing);  // bad pair lists fail before the model loads
  Timer total;
  auto matcher = MakeMatcher(matcher_options);
  if (!dense_store.empty()) {
    StoredDenseMatcher stored(matcher.get(), dense_store);
    RunMatchStage(db, image_path, stored, o);
    LOG_INFO << stored.hits() << " dense matches reused from " << dense_store;
  } else {
    RunMatchStage(db, image_path, *matcher, o);
  }
  LOG_INFO << "where the time went:\n" << Profile::Global().Table(total.ElapsedSeconds());
  return 0;
}

}  // namespace

int RunMatch(int argc, char** argv) { return MatchCommand(argc, argv, false); }

int RunMergeShards(int argc, char** argv) { return MatchCommand(argc, argv, true); }

int RunVerify(int argc, char** argv) {
  std::string database_path;
  VerifyStageOptions o;
  OptionParser p("rgm verify --database_path DB [options]\n\n"
                 "Geometric verification of every matched pair as COLMAP 3.8 does it (E with prior focal lengths,\n"
                 "else F; H for planar/panoramic scenes); writes two_view_geometries. Resumes.");
  AddDatabasePath(p, &database_path);
  p.Add("overwrite", &o.overwrite, "re-verify pairs that already have a two-view geometry");
  p.Add("threads", &o.threads, "threads (0: all cores)");
  AddVerifyOptions(p, &o);
  if (!p.Parse(argc, argv)) return 0;
  CheckVerifyOptions(o);
  RequireDatabase(database_path);
  const FileLock lock = LockDatabase(database_path);
  Database db(database_path);
  RunVerifyStage(db, o);
  return 0;
}

int RunMap(int argc, char** argv) {
  std::string database_path, image_path, workspace_path;
  MapStageOptions o;
  PoseGraphOptions pg;
  OptionParser p("rgm map --database_path DB --image_path IMAGES --workspace_path WS [--Mapper.* ...]\n\n"
                 "Runs colmap mapper and colmap bundle_adjuster (or, with --Mapper.type global, the pose graph\n"
                 "and colmap point_triangulator + bundle_adjuster); writes WS/sparse/0 (the largest model) and\n"
                 "WS/report.json.");
  AddDatabasePath(p, &database_path);
  AddImagePath(p, &image_path);
  AddWorkspacePath(p, &workspace_path);
  AddMapOptions(p, &o);
  AddPoseGraphOptions(p, &pg);
  if (!p.Parse(argc, argv)) return 0;
  FindColmapBinary(o.colmap.binary);
  CheckMapOptions(o);
  if (o.type == MapperType::kGlobal) CheckPoseGraphOptions(pg);
  RequireWorkspace(workspace_path, "workspace_path");
  const FileLock lock = LockWorkspace(workspace_path);
  o.colmap.log_path = (fs::path(workspace_path) / "colmap.log").string();
  const MapStats s = RunMapStage(database_path, image_path, workspace_path, o, pg);
  JsonObject report;
  report.Add("registered_images", s.summary.num_images)
      .Add("points", s.summary.num_points)
      .Add("mean_track_length", s.summary.mean_track_length)
      .Add("mean_reprojection_error", s.summary.mean_reprojection_error)
      .Add("stage_seconds",
           JsonObject().Add("mapper", s.seconds_mapper).Add("bundle_adjuster", s.seconds_bundle_adjuster));
  WriteFileAtomically((fs::path(workspace_path) / "report.json").string(), report.Document());
  return 0;
}

int RunReconstruct(int argc, char** argv) {
  std::string image_path, workspace_path, database_path;
  ImageReaderOptions reader;
  DenseMatcherOptions matcher_options;
  MatchStageOptions match;
  VerifyStageOptions verify;
  MapStageOptions map;
  PoseGraphOptions posegraph;
  bool skip_database = false, skip_match = false, skip_verify = false, skip_map = false;
  OptionParser p("rgm reconstruct --image_path IMAGES --workspace_path WS [options]\n\n"
                 "The whole pipeline: database_creator -> match (RGM) -> verify -> map (colmap mapper +\n"
                 "bundle_adjuster). Writes WS/database.db, WS/sparse/0 and WS/report.json. Rerunning resumes.");
  AddImagePath(p, &image_path);
  AddWorkspacePath(p, &workspace_path);
  AddDatabasePath(p, &database_path, false, "the database (default: WS/database.db)");
  p.Add("skip_database_creator", &skip_database, "skip the database_creator stage");
  p.Add("skip_match", &skip_match, "skip the match stage");
  p.Add("skip_verify", &skip_verify, "skip the verify stage");
  p.Add("skip_map", &skip_map, "skip the map stage");
  p.Add("overwrite_keypoints", &match.overwrite_keypoints, "replace keypoints and matches already in the database");
  AddImageReaderOptions(p, &reader);
  AddPairingOptions(p, &match.pairing);
  AddMatcherOptions(p, &matcher_options);
  AddSamplingOptions(p, &match.sampling);
  AddKeypointMergeOptions(p, &match.merge);
  AddKeypointOptions(p, &match);
  AddVerifyOptions(p, &verify);
  AddMapOptions(p, &map);
  AddPoseGraphOptions(p, &posegraph);
  if (!p.Parse(argc, argv)) return 0;
  // Every option checked before anything is loaded or written.
  CheckPairingOptions(match.pairing);
  CheckImageReaderOptions(reader);
  CheckMatcherOptions(matcher_options);
  CheckSamplingOptions(match.sampling);
  CheckKeypointMergeOptions(match.merge);
  CheckMatchStageOptions(match);
  CheckVerifyOptions(verify);
  if (!skip_map) {
    FindColmapBinary(map.colmap.binary);  // fail before hours of matching
    CheckMapOptions(map);
    if (map.type == MapperType::kGlobal) CheckPoseGraphOptions(posegraph);
  }
  RequireFolder(image_path, "image_path");
  RequireWorkspace(workspace_path, "workspace_path");
  if (database_path.empty()) database_path = (fs::path(workspace_path) / "database.db").string();
  map.colmap.log_path = (fs::path(workspace_path) / "colmap.log").string();

  const FileLock workspace_lock = LockWorkspace(workspace_path);
  const FileLock database_lock = LockDatabase(database_path);
  std::vector<std::pair<std::string, double>> times;
  Timer total;
  Database db(database_path);
  ImportStats import_stats;
  MatchStats match_stats;
  VerifyStats verify_stats;
  MapStats map_stats;
  Timer t;
  if (!skip_database) {
    Banner(1, 4, "database_creator");
    import_stats = ImportImages(db, image_path, reader);
    LOG_INFO << db.NumImages() << " images, " << db.NumCameras() << " cameras";
    times.emplace_back("database_creator", t.ElapsedSeconds());
  }
  if (!skip_match) {
    Banner(2, 4, "match");
    t.Restart();
    auto matcher = MakeMatcher(matcher_options);
    match_stats = RunMatchStage(db, image_path, *matcher, match);
    times.emplace_back("match", t.ElapsedSeconds());
  }
  if (!skip_verify) {
    Banner(3, 4, "verify");
    t.Restart();
    verify_stats = RunVerifyStage(db, verify);
    times.emplace_back("verify", t.ElapsedSeconds());
  }
  if (!skip_map) {
    Banner(4, 4, "map");
    t.Restart();
    map_stats = RunMapStage(database_path, image_path, workspace_path, map, posegraph);
    times.emplace_back("mapper", map_stats.seconds_mapper);
    times.emplace_back("bundle_adjuster", map_stats.seconds_bundle_adjuster);
  }
  // Without the map stage the report describes the model already there, if any.
  const fs::path existing = fs::path(workspace_path) / "sparse" / "0";
  if (skip_map && fs::is_directory(existing)) {
    map_stats.summary = Summarise(ReadModel(existing.string()));
    for (const auto& entry : fs::directory_iterator(existing.parent_path())) map_stats.num_models += entry.is_directory();
  }
  for (const auto& [stage, seconds] : times) Profile::Global().Add(stage, seconds);  // the parents of the sections
  const std::string report_path = (fs::path(workspace_path) / "report.json").string();
  JsonObject stage_seconds;
  for (const auto& [stage, seconds] : times) stage_seconds.Add(stage, seconds);
  JsonObject report;
  report.Add("image_path", image_path)
      .Add("images", static_cast<int64_t>(db.NumImages()))
      .Add("registered_images", map_stats.summary.num_images)
      .Add("points", map_stats.summary.num_points)
      .Add("mean_track_length", map_stats.summary.mean_track_length)
      .Add("mean_reprojection_error", map_stats.summary.mean_reprojection_error)
      .Add("map_skipped", skip_map)
      .Add("models", map_stats.num_models)
      .Add("matched_pairs", static_cast<int64_t>(db.NumMatchedPairs()))
      .Add("verified_pairs", static_cast<int64_t>(db.NumVerifiedPairs()))
      .Add("keypoints", match_stats.keypoints)
      .Add("refinement_input", match_stats.refinement_input)
      .Add("refinement_kept", match_stats.refinement_kept)
      .Add("pairs_weak", static_cast<int64_t>(match_stats.pairs_weak))
      .Add("pairs_aligned", static_cast<int64_t>(match_stats.pairs_aligned))
      .Add("guided_matches", match_stats.guided_verified)
      .Add("keypoints_adjusted", match_stats.keypoints_moved)
      .Add("stage_seconds", stage_seconds)
      .AddJson("profile", Profile::Global().Json())
      .Add("total_seconds", total.ElapsedSeconds());
  WriteFileAtomically(report_path, report.Document());
  LOG_INFO << "where the time went:\n" << Profile::Global().Table(total.ElapsedSeconds());
  LOG_INFO << "done in " << FormatDuration(total.ElapsedSeconds()) << ": " << map_stats.summary.num_images << "/"
           << db.NumImages() << " images registered, " << map_stats.summary.num_points << " points; report "
           << report_path;
  return 0;
}

}  // namespace rgm
