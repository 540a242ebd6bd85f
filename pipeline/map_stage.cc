#include <algorithm>
#include <filesystem>
#include <iomanip>
#include <map>
#include <optional>

#include "global/global_mapper.h"
#include "pipeline/stages.h"
#include "sfm/staged_folder.h"
#include "util/logging.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {

const ChoiceTable<MapperType>& MapperTypeChoices() {
  static const ChoiceTable<MapperType> table = {{"incremental", MapperType::kIncremental},
                                                {"global", MapperType::kGlobal},
                                                {"glomap", MapperType::kGlomap}};
  return table;
}

// colmap mapper keeps a model only when it has --Mapper.min_model_size (10)
// images or more: on a small collection where two images do not belong, the
// other nine are reconstructed, discarded and tried again from every initial
// pair (measured: 56 attempts, 3.5 minutes, no model). Unless the user chose,
// the limit is half the collection (at least 3), 10 from 20 images on.
std::map<std::string, std::string> MapperOptionsFor(const std::string& database_path,
                                                    const std::map<std::string, std::string>& given) {
  RequireDatabase(database_path);  // Database() would make an empty one
  std::map<std::string, std::string> options = given;
  const int64_t images = Database(database_path).NumImages();
  // From this many images on, the ratio and the threads below change.
  const bool large = images >= 100;
  if (!options.count("Mapper.min_model_size")) {
    const int64_t limit = std::min<int64_t>(10, std::max<int64_t>(3, images / 2));
    if (limit < 10) {
      options["Mapper.min_model_size"] = std::to_string(limit);
      LOG_INFO << images << " images: --Mapper.min_model_size " << limit << " (colmap's 10 would discard a model of "
               << "most of them)";
    }
  }
  // Global bundle adjustments when the model has grown by 30 % in images or
  // points, from 100 images on when it has doubled (colmap's 10 % growth from
  // the first two images to 200 is ~48 of them, 30 % ~17, doubling ~7, each
  // over every dense track; the local adjustments hold the model between
  // them, and the mapper ends with one). Measured, the mapper alone on fixed
  // databases: a 200-image collection 412 s at 1.1 and 317 s at 1.3
  // (BENCHMARKS.md, model AUC@5 97.2 and 97.1), 248 s at 1.3 and
  // 182 s at 2.0 (97.24 and 97.11); 100 images 66 s at 1.3 and
  // 52 s at 2.0 (97.38 and 97.57). Not below 100 images: there the early
  // adjustments decide what registers, and they cost little. A weak 6-image
  // scene (tests/pipeline/slurm_test.cc) registered 6 images up to 1.5 and 4
  // from 1.6; Herz-Jesus-P25 would have saved 2.6 s at 2.0 (17.5 -> 15 s).
  for (const char* ratio : {"Mapper.ba_global_images_ratio", "Mapper.ba_global_points_ratio"}) {
    if (!options.count(ratio)) options[ratio] = large ? "2.0" : "1.3";
  }
  // One local bundle adjustment per registered image instead of up to two
  // (the second reruns it after merging and completing tracks). Measured
  // (BENCHMARKS.md, the mapper alone on fixed databases, twice
  // each): Herz-Jesus-P25 20.3-20.8 -> 17.8-18.6 s, fountain-P11 6.8 ->
  // 6.4-6.5 s, Herz-Jesus-P8 4.0 -> 3.2-3.5 s; reconstruction AUC@5 92.57,
  // 93.01 and 93.47 before, 92.57, 93.01 and 93.54 after.
  if (!options.count("Mapper.ba_local_max_refinements")) options["Mapper.ba_local_max_refinements"] = "1";
  // Below 100 images every bundle adjustment on one thread: colmap starts
  // Ceres's threads from 50000 residuals, and for adjustments of this size
  // they cost more than they give. Measured, the mapper alone on fixed
  // databases (BENCHMARKS.md): fountain-P11 6.4 -> 4.9 s,
  // Herz-Jesus-P25 17.6 -> 15.3-16.0 s, the same models; at 200 images
  // 256 s against 248 s, so not there.
  if (!large && !options.count("Mapper.ba_min_num_residuals_for_multi_threading")) {
    options["Mapper.ba_min_num_residuals_for_multi_threading"] = "1000000000";
  }
  // Below 100 images at most 10 Gauss-Newton iterations per local bundle
  // adjustment (colmap 3.8's default 25; COLMAP 4's none set): the global
  // adjustments and the final one refine what a local one left. Measured
  // (issue 47, the mapper alone on fixed databases, COLMAP 4.2.1):
  // Herz-Jesus-P25 7.8 -> 6.6 s, P25 every 2nd 1.65 -> 1.28 s, fountain-P11
  // 3.0 -> 2.8 s, Herz-Jesus-P8 1.73 -> 1.49 s, the rendered courtyard the
  // same 1.3 s; colmap 3.8 on P25 14.5 -> 11.4 s. AUC@5 the same on all
  // (fountain every 3rd +0.3), the courtyard's 94.9 included; 5 and 7
  // iterations gave the same AUC@5 again, not kept for the margin. Not from
  // 100 images, where the local adjustments hold the model between global ones.
  if (!large && !options.count("Mapper.ba_local_max_num_iterations")) {
    options["Mapper.ba_local_max_num_iterations"] = "10";
  }
  // Not Ceres's function tolerance for the global adjustments
  // (--Mapper.ba_global_function_tolerance 1e-6 instead of colmap's 0): 7-14 %
  // faster on the development scenes, but the 50-image collection of
  // scripts/scale_benchmark.sh came out wrong with it, every image registered
  // and poses 89 degrees off (BENCHMARKS.md).
  return options;
}

namespace {

// The database and the image folder a mapper reads: UserErrors naming them
// when missing (Database() would make an empty database).
void RequireMapInputs(const std::string& database_path, const std::string& image_path) {
  std::error_code ec;
  RequireDatabase(database_path);
  if (!fs::is_directory(image_path, ec)) RGM_USER_ERROR << image_path << ": image folder does not exist";
}

}  // namespace

// COLMAP opens older schemas (it migrates them); newer ones it cannot.
void RequireColmapReadsSchema(const Database& db, const ColmapOptions& colmap) {
  std::string version;
  try {
    version = ColmapVersion(colmap);
  } catch (const UserError&) {
    return;  // no binary: running it names that
  }
  if (version.empty()) return;
  const SchemaVersion reads = SchemaForColmapVersion(version);
  const DatabaseSchema& has = db.schema();
  if (has.frames && !SchemaFor(reads).frames) {
    RGM_USER_ERROR << db.path() << ": a database in COLMAP " << has.name << "'s schema, which colmap " << version
                   << " (" << colmap.binary << ") cannot read: pass --colmap_path a COLMAP " << has.name
                   << " or newer (the colmap that made it)";
  }
}

namespace {

// The largest model of a mapper's output folder renamed to 0 (swapped with
// the 0 there); returns the number of models. UserError when there is none.
int LargestModelFirst(const fs::path& sparse, const std::string& mapper, const std::string& log_path) {
  const std::string largest = LargestModel(sparse.string());
  if (largest.empty()) {
    RGM_USER_ERROR << mapper << " produced no model (too few verified matches?); log: " << log_path;
  }
  int models = 0;
  for (const auto& entry : fs::directory_iterator(sparse)) models += entry.is_directory();
  const fs::path zero = sparse / "0";
  if (fs::path(largest) != zero) {
    const fs::path tmp = sparse / "tmp_swap";
    fs::rename(zero, tmp);
    fs::rename(largest, zero);
    fs::rename(tmp, largest);
  }
  return models;
}

// COLMAP 4's global mapper (GLOMAP) into WS/sparse, the largest model as 0.
// It and its view_graph_calibrator (run first when no camera has a focal
// length prior: GLOMAP starts from the cameras' focal lengths) write into the
// database they are given (focal lengths, two-view geometries, a schema
// migration), so they get a copy: rgm's database stays as rgm made it, and
// reruns resume from it.
MapStats RunGlomap(const std::string& database_path, const std::string& image_path, const std::string& workspace_path,
                   const MapStageOptions& o) {
  MapStats stats;
  RequireMapInputs(database_path, image_path);
  StagedFolder staged((fs::path(workspace_path) / "sparse").string());
  const fs::path sparse = staged.path();
  const std::string copy = (fs::path(workspace_path) / "glomap_database.db").string();
  Timer timer;
  bool priors = false;
  {
    Database db(database_path);
    for (const Camera& camera : db.ReadAllCameras()) priors |= camera.prior_focal_length;
    db.CopyTo(copy);
  }
  if (!priors) {
    LOG_INFO << "no camera has a focal length prior: colmap view_graph_calibrator first (on " << copy << ")";
    RunColmap(o.colmap, "view_graph_calibrator", {"--database_path", copy});
  }
  LOG_INFO << "running colmap global_mapper (GLOMAP) on " << copy << " (log: " << o.colmap.log_path << ")";
  std::vector<std::string> args = {"--database_path", copy, "--image_path", image_path, "--output_path",
                                   sparse.string()};
  const auto extra = OptionArgs(o.colmap.global_mapper_options);
  args.insert(args.end(), extra.begin(), extra.end());
  RunColmap(o.colmap, "global_mapper", args);
  stats.seconds_mapper = timer.ElapsedSeconds();
  std::error_code ec;
  fs::remove(copy, ec);
  for (const char* suffix : {"-wal", "-shm"}) fs::remove(copy + suffix, ec);
  stats.num_models = LargestModelFirst(sparse, "colmap global_mapper", o.colmap.log_path);
  stats.summary = Summarise(ReadModel((sparse / "0").string()));
  staged.Commit();
  LOG_INFO << "GLOMAP model 0: " << stats.summary.num_images << " images, " << stats.summary.num_points
           << " points, mean track " << stats.summary.mean_track_length << ", mean reprojection error "
           << stats.summary.mean_reprojection_error << " px (" << stats.num_models << " model(s))";
  return stats;
}

// The --Mapper.* arguments of colmap mapper: the user's, and rgm's defaults
// where the user gave none (under either version's name); RunColmap passes
// them as the binary at hand names them.
std::vector<std::string> MapperArgs(const std::string& database_path, const MapStageOptions& o,
                                     const std::map<std::string, std::string>& defaults = {}) {
  const std::map<std::string, std::string>& given = o.colmap.mapper_options;
  std::map<std::string, std::string> options = given;
  for (const auto& [name, value] : defaults) {
    if (!given.count(name) && !given.count(OtherVersionName(name))) options.emplace(name, value);
  }
  for (const auto& [name, value] : MapperOptionsFor(database_path, given)) {
    if (!given.count(OtherVersionName(name))) options.emplace(name, value);
  }
  return OptionArgs(options);
}

// --bundle_adjust 1, or --BundleAdjustment.* given (the user asked for the
// bundle adjuster): colmap bundle_adjuster on the model, timed into stats.
void BundleAdjustIfAsked(const MapStageOptions& o, const fs::path& model, const char* which, MapStats* stats) {
  if (!o.bundle_adjust && o.colmap.ba_options.empty()) return;
  Timer timer;
  LOG_INFO << "running colmap bundle_adjuster on the " << which << " model";
  RunBundleAdjuster(o.colmap, model.string());
  stats->seconds_bundle_adjuster += timer.ElapsedSeconds();
}

MapStats RunIncremental(const std::string& database_path, const std::string& image_path,
                     const std::string& workspace_path, const MapStageOptions& o) {
  MapStats stats;
  RequireMapInputs(database_path, image_path);
  // A fresh mapper output, built beside WS/sparse and swapped in only when
  // complete: a failed run leaves the model in use as it was.
  StagedFolder staged((fs::path(workspace_path) / "sparse").string());
  const fs::path sparse = staged.path();

  Timer timer;
  std::vector<std::string> args = {"--database_path", database_path, "--image_path", image_path, "--output_path",
                                   sparse.string()};
  const auto extra = MapperArgs(database_path, o);
  args.insert(args.end(), extra.begin(), extra.end());
  LOG_INFO << "running colmap mapper (log: " << o.colmap.log_path << ")";
  RunColmap(o.colmap, "mapper", args);
  stats.seconds_mapper = timer.ElapsedSeconds();

  stats.num_models = LargestModelFirst(sparse, "colmap mapper", o.colmap.log_path);
  const fs::path zero = sparse / "0";
  BundleAdjustIfAsked(o, zero, "largest", &stats);
  if (o.retriangulation_max_error > 0) {
    // Second pass: tracks merged, completed and filtered at a tighter
    // threshold on the finished model, then adjusted again.
    timer.Restart();
    std::error_code ec;
    const fs::path second = sparse / "second_pass";
    fs::remove_all(second, ec);
    fs::create_directories(second);
    const std::string e = std::to_string(o.retriangulation_max_error);
    LOG_INFO << "second pass: colmap point_triangulator and bundle_adjuster at " << e << " px";
    RunColmap(o.colmap, "point_triangulator",
              {"--database_path", database_path, "--image_path", image_path, "--input_path", zero.string(),
               "--output_path", second.string(), "--clear_points", "0", "--Mapper.tri_merge_max_reproj_error", e,
               "--Mapper.tri_complete_max_reproj_error", e, "--Mapper.filter_max_reproj_error", e});
    RunBundleAdjuster(o.colmap, second.string());
    // Swapped in only once complete.
    const fs::path first = sparse / "first_pass";
    fs::remove_all(first, ec);
    fs::rename(zero, first);
    fs::rename(second, zero);
    fs::remove_all(first, ec);
    stats.seconds_bundle_adjuster += timer.ElapsedSeconds();
  }
  stats.summary = Summarise(ReadModel(zero.string()));
  staged.Commit();
  LOG_INFO << "model 0: " << stats.summary.num_images << " images, " << stats.summary.num_points << " points, mean track "
           << stats.summary.mean_track_length << ", mean reprojection error " << stats.summary.mean_reprojection_error
           << " px (" << stats.num_models << " model(s))";
  return stats;
}

// The workspace's model when this run extends it, and the database's images
// by id (the model's among them under the same ids).
struct Extension {
  Model model;
  std::map<int64_t, std::string> names;
  int ImagesToAdd() const { return static_cast<int>(names.size() - model.images.size()); }
};

// Empty when the run maps from scratch, saying why.
std::optional<Extension> ModelToExtend(const std::string& database_path, const std::string& workspace_path,
                                       const MapStageOptions& o) {
  const fs::path zero = fs::path(workspace_path) / "sparse" / "0";
  std::error_code ec;
  if (o.from_scratch || !fs::is_directory(zero, ec)) return std::nullopt;
  Model model;
  try {
    model = ReadModel(zero.string());
  } catch (const UserError& e) {
    LOG_WARN << "the model in " << zero.string() << " cannot be read (" << e.what() << "): mapping from scratch";
    return std::nullopt;
  }
  std::map<int64_t, std::string> names;
  for (const Image& im : Database(database_path).ReadAllImages()) names[im.image_id] = im.name;
  for (const auto& [id, image] : model.images) {
    const auto it = names.find(id);
    if (it == names.end() || it->second != image.name) {
      LOG_WARN << zero.string() << ": its image " << id << " (" << image.name << ") is not image " << id
               << " of the database: mapping from scratch";
      return std::nullopt;
    }
  }
  Extension extension{std::move(model), std::move(names)};
  if (extension.ImagesToAdd() == 0 || extension.model.images.empty()) {
    LOG_INFO << "the model in " << zero.string() << " holds every image of the database: mapping again from scratch";
    return std::nullopt;
  }
  return extension;
}

// colmap mapper --input_path on the workspace's model, its observations
// carried onto the database's keypoints first; swapped in for WS/sparse only
// when every image of the old model is still in it.
MapStats ExtendModel(const Extension& extension, const std::string& database_path, const std::string& image_path,
                     const std::string& workspace_path, const MapStageOptions& o) {
  const Model& old = extension.model;
  MapStats stats;
  GrowthStats& g = stats.growth;
  g.images_before = static_cast<int>(old.images.size());
  g.images_to_add = extension.ImagesToAdd();
  LOG_INFO << "extending the model of " << g.images_before << " images with the " << g.images_to_add
           << " images of the database it lacks (colmap mapper --input_path; --Mapper.from_scratch 1 maps every "
           << "image again)";
  StagedFolder staged((fs::path(workspace_path) / "sparse").string());
  const fs::path sparse = staged.path(), input = sparse / "input", zero = sparse / "0";
  fs::create_directories(input);
  fs::create_directories(zero);
  {
    Database db(database_path);
    std::map<int64_t, Keypoints> keypoints;
    for (const auto& [id, image] : old.images) keypoints[id] = db.ReadKeypoints(id);
    WriteBinaryModel(CarryOntoKeypoints(old, keypoints, o.carry_max_shift_px, &g.carry), input.string());
  }
  LOG_INFO << "the model's observations carried onto the database's keypoints: " << g.carry.carried << " of "
           << g.carry.observations << " (mean shift " << std::setprecision(3) << g.carry.mean_shift_px << " px), "
           << g.carry.points_kept << " of " << g.carry.points << " points kept";
  Timer timer;
  std::vector<std::string> args = {"--database_path", database_path, "--image_path", image_path, "--input_path",
                                   input.string(), "--output_path", zero.string()};
  // The model starts adjusted: global adjustments when it has doubled (and
  // the mapper's last), not at 30 % growth. Measured on Herz-Jesus-P25 grown
  // from 17 images by 8: 7.6 s with one at 1.3, 6.6 s without, both AUC@5
  // 92.7 (BENCHMARKS.md).
  const auto extra = MapperArgs(database_path, o, {{"Mapper.ba_global_images_ratio", "2.0"},
                                                   {"Mapper.ba_global_points_ratio", "2.0"}});
  args.insert(args.end(), extra.begin(), extra.end());
  LOG_INFO << "running colmap mapper on the model (log: " << o.colmap.log_path << ")";
  RunColmap(o.colmap, "mapper", args);
  stats.seconds_mapper = timer.ElapsedSeconds();
  std::error_code ec;
  fs::remove_all(input, ec);
  BundleAdjustIfAsked(o, zero, "extended", &stats);
  const Model grown = ReadModel(zero.string());
  int lost = 0;
  for (const auto& [id, image] : old.images) lost += grown.images.count(id) ? 0 : 1;
  if (lost > 0) {
    RGM_USER_ERROR << "colmap mapper left " << lost << " of the model's " << g.images_before << " images out of the "
                   << "extended model: the model in use is kept (log: " << o.colmap.log_path
                   << "; --Mapper.from_scratch 1 maps every image again)";
  }
  for (const auto& [id, name] : extension.names) {
    if (old.images.count(id)) continue;
    if (grown.images.count(id)) {
      ++g.images_added;
    } else {
      g.not_registered.push_back(name);
    }
  }
  g.old_poses = ComparePoses(old, grown);
  g.extended = true;
  stats.num_models = 1;
  stats.summary = Summarise(grown);
  staged.Commit();
  LOG_INFO << "model 0 extended: " << g.images_added << " of " << g.images_to_add << " images added, "
           << stats.summary.num_images << " images, " << stats.summary.num_points << " points; the old images moved "
           << "by at most " << std::setprecision(3) << g.old_poses.max_rotation_deg << " degrees and "
           << 100 * g.old_poses.max_centre_share << " % of the scene (median " << g.old_poses.median_rotation_deg
           << " degrees, " << 100 * g.old_poses.median_centre_share << " %)";
  for (const std::string& name : g.not_registered) LOG_WARN << name << ": not registered into the model";
  return stats;
}

// The colmap command that takes the stage's --Mapper.* options.
const char* MapperCommandOf(MapperType type) {
  return type == MapperType::kGlobal ? "point_triangulator" : type == MapperType::kGlomap ? "global_mapper" : "mapper";
}

}  // namespace

void PrefetchMapStageHelp(const MapStageOptions& o) {
  std::vector<std::string> commands = {MapperCommandOf(o.type)};
  if (o.type == MapperType::kGlomap) commands.push_back("view_graph_calibrator");
  if (o.retriangulation_max_error > 0) commands.push_back("point_triangulator");
  if (o.bundle_adjust || o.retriangulation_max_error > 0) commands.push_back("bundle_adjuster");
  PrefetchColmapHelp(o.colmap, commands);
}

void MapStageOptions::Check() const {
  CheckOption(carry_max_shift_px > 0, "Mapper.carry_max_shift", carry_max_shift_px, "must be positive");
  CheckOption(retriangulation_max_error >= 0, "Retriangulation.max_error", retriangulation_max_error,
              "must not be negative (0: off)");
  if (type == MapperType::kGlobal) global.Check();
  if (type != MapperType::kIncremental && retriangulation_max_error > 0) {
    RGM_USER_ERROR << "--Retriangulation.max_error: a second pass of colmap's incremental models, with "
                   << "--Mapper.type incremental only (the global path triangulates in rounds of its own)";
  }
  if (type != MapperType::kGlomap && !colmap.global_mapper_options.empty()) {
    RGM_USER_ERROR << "--" << colmap.global_mapper_options.begin()->first
                   << ": options of COLMAP 4's global_mapper apply with --Mapper.type glomap only";
  }
  if (type == MapperType::kGlomap) {
    if (!ColmapHasCommand(colmap, "global_mapper")) {
      const std::string version = ColmapVersion(colmap);
      RGM_USER_ERROR << "--Mapper.type glomap: " << colmap.binary << (version.empty() ? "" : " (COLMAP " + version + ")")
                     << " has no global_mapper, which came with COLMAP 4.0 (pass one with --colmap_path, or use "
                     << "--Mapper.type global, rgm's own global path)";
    }
    if (!colmap.mapper_options.empty() || !colmap.ba_options.empty()) {
      const auto& given = colmap.mapper_options.empty() ? colmap.ba_options : colmap.mapper_options;
      RGM_USER_ERROR << "--" << given.begin()->first << ": --Mapper.type glomap runs COLMAP 4's global_mapper, "
                     << "whose options are --GlobalMapper.*";
    }
  }
  colmap.Check(MapperCommandOf(type));
}

MapStats RunMapStage(const std::string& database_path, const std::string& image_path,
                     const std::string& workspace_path, const MapStageOptions& map) {
  map.Check();
  if (const auto extension = ModelToExtend(database_path, workspace_path, map)) {
    return ExtendModel(*extension, database_path, image_path, workspace_path, map);
  }
  if (map.type == MapperType::kIncremental) return RunIncremental(database_path, image_path, workspace_path, map);
  if (map.type == MapperType::kGlomap) return RunGlomap(database_path, image_path, workspace_path, map);
  const GlobalMapperResult r = RunGlobalMapper(database_path, image_path, workspace_path, map.global, &map.colmap);
  MapStats stats;
  stats.num_models = 1;
  stats.summary = r.summary;
  stats.seconds_mapper = r.seconds_averaging + r.seconds_triangulation;
  stats.seconds_bundle_adjuster = r.seconds_bundle_adjustment;
  // --BundleAdjustment.* alone already ran colmap's adjuster in each round,
  // in place of rgm's: only --bundle_adjust 1 asks for it once more.
  if (map.bundle_adjust) BundleAdjustIfAsked(map, fs::path(workspace_path) / "sparse" / "0", "global", &stats);
  LOG_INFO << "global model: " << r.summary.num_images << " images, " << r.summary.num_points << " points, mean track "
           << r.summary.mean_track_length << ", mean reprojection error " << r.summary.mean_reprojection_error << " px";
  return stats;
}

}  // namespace rgm
