// database_creator, match, verify, map and reconstruct.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "matcher/dense_match_store.h"
#include "plugin/commands.h"
#include "pipeline/reconstruction.h"
#include "plugin/option_groups.h"
#include "util/files.h"
#include "util/json.h"
#include "util/logging.h"
#include "util/profile.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

void RequireFolder(const std::string& path, const char* option) {
  std::error_code ec;
  if (path.empty()) RGM_USER_ERROR << "missing --" << option;
  if (!fs::is_directory(path, ec)) RGM_USER_ERROR << path << ": folder given by --" << option << " does not exist";
}

}  // namespace

int RunDatabaseCreator(int argc, char** argv) {
  std::string database_path, image_path, schema;
  ImageReaderOptions reader;
  ColmapOptions colmap;
  OptionParser p("rgm database_creator --database_path DB [--image_path IMAGES]\n\n"
                 "Creates a COLMAP database with the schema of the colmap binary rgm drives (--colmap_path; the\n"
                 "same tables as its colmap database_creator), or of --database_schema. An existing database\n"
                 "keeps its schema. With --image_path, also adds the images and their cameras.");
  AddDatabasePath(p, &database_path);
  AddImagePath(p, &image_path, false, "folder of images to add (optional)");
  AddColmapPath(p, &colmap);
  AddDatabaseSchema(p, &schema);
  AddImageReaderOptions(p, &reader);
  if (!p.Parse(argc, argv)) return 0;
  reader.Check();
  const SchemaVersion create = SchemaForNewDatabase(colmap, schema);
  const FileLock lock = LockDatabase(database_path);
  Database db(database_path, create);
  if (db.schema().version != create) {
    LOG_INFO << database_path << ": already a database of COLMAP " << db.schema().name << "'s schema; kept as it is";
  }
  if (!image_path.empty()) {
    const ImportStats s = ImportImages(db, image_path, reader);
    LOG_INFO << "images: " << s.images_added << " added, " << s.images_total - s.images_added << " already present; "
             << s.cameras_added << " cameras added (" << s.exif_focal << " with an EXIF focal length); "
             << s.gps_priors << " EXIF GPS positions as priors";
  }
  LOG_INFO << database_path << " (COLMAP " << db.schema().name << " schema): " << db.NumCameras() << " cameras, "
           << db.NumImages() << " images";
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
  matcher_options.Check();
  o.Check();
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
  // Bad pair lists fail before the model loads (retrieval's pairs need it).
  if (ResolvedPairingMode(o.pairing, static_cast<int>(names.size())) != PairingMode::kRetrieval) MakePairs(names, o.pairing);
  Timer total;
  auto matcher = MakeMatcher(MatcherOptionsFor(o, matcher_options));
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
  o.Check();
  RequireDatabase(database_path);
  const FileLock lock = LockDatabase(database_path);
  Database db(database_path);
  RunVerifyStage(db, o);
  return 0;
}

int RunMap(int argc, char** argv) {
  std::string database_path, image_path, workspace_path;
  MapStageOptions o;
  OptionParser p("rgm map --database_path DB --image_path IMAGES --workspace_path WS [--Mapper.* ...]\n\n"
                 "The global path by default (rotation and position averaging, then colmap point_triangulator\n"
                 "and rgm's robust bundle adjustment in rounds), or colmap mapper with --Mapper.type\n"
                 "incremental; writes WS/sparse/0 (the largest model) and WS/report.json.");
  AddDatabasePath(p, &database_path);
  AddImagePath(p, &image_path);
  AddWorkspacePath(p, &workspace_path);
  AddMapOptions(p, &o);
  if (!p.Parse(argc, argv)) return 0;
  PrefetchMapStageHelp(o);
  o.Check();
  RequireDatabase(database_path);
  RequireColmapReadsSchema(Database(database_path), o.colmap);  // before the workspace is made
  RequireWorkspace(workspace_path, "workspace_path");
  const FileLock lock = LockWorkspace(workspace_path);
  o.colmap.log_path = (fs::path(workspace_path) / "colmap.log").string();
  Timer total;
  const MapStats s = RunMapStage(database_path, image_path, workspace_path, o);
  RunReport()
      .Model(s)
      .Times({{"mapper", s.seconds_mapper}, {"bundle_adjuster", s.seconds_bundle_adjuster}}, total.ElapsedSeconds())
      .Write(workspace_path);
  return 0;
}

int RunReconstruct(int argc, char** argv) {
  ReconstructionOptions o;
  OptionParser p("rgm reconstruct --image_path IMAGES --workspace_path WS [options]\n\n"
                 "The whole pipeline: database_creator -> match (RGM) -> verify -> map (the global path, or\n"
                 "colmap mapper with --Mapper.type incremental). Writes WS/database.db, WS/sparse/0 and\n"
                 "WS/report.json. Rerunning resumes.");
  AddImagePath(p, &o.image_path);
  AddWorkspacePath(p, &o.workspace_path);
  AddDatabasePath(p, &o.database_path, false, "the database (default: WS/database.db)");
  AddDatabaseSchema(p, &o.database_schema);
  p.Add("skip_database_creator", &o.skip_database, "skip the database_creator stage");
  p.Add("skip_match", &o.skip_match, "skip the match stage");
  p.Add("skip_verify", &o.skip_verify, "skip the verify stage");
  p.Add("skip_map", &o.skip_map, "skip the map stage");
  p.Add("overwrite_keypoints", &o.match.overwrite_keypoints, "replace keypoints and matches already in the database");
  AddImageReaderOptions(p, &o.reader);
  AddPairingOptions(p, &o.match.pairing);
  AddMatcherOptions(p, &o.matcher);
  AddSamplingOptions(p, &o.match.sampling);
  AddKeypointMergeOptions(p, &o.match.merge);
  AddKeypointOptions(p, &o.match);
  AddVerifyOptions(p, &o.verify);
  AddMapOptions(p, &o.map);
  p.Add("report_page", &o.report_page, "write WS/report.html at the end (see rgm report)");
  p.Add("gt_path", &o.report.gt_path, "ground-truth cameras (a COLMAP model folder) for the report page");
  AddReportOptions(p, &o.report);
  if (!p.Parse(argc, argv)) return 0;
  o.Check();
  RequireFolder(o.image_path, "image_path");
  RequireWorkspace(o.workspace_path, "workspace_path");
  RunReconstruction(o);
  return 0;
}

}  // namespace rgm
