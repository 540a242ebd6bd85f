// The stages of `rgm reconstruct`, each usable alone (GLOMAP's layout: a
// named stage with its options; the commands in plugin/cmd_pipeline.cc
// print each stage's banner and time it):
//   ImportImages   image folder -> cameras and images in the database
//   RunMatchStage  dense matches -> shared keypoints and matches
//   RunVerifyStage matches -> two-view geometries
//   RunMapStage    incremental: colmap mapper + bundle_adjuster; global: the
//                  pose graph (global/global_mapper.h) + point_triangulator
//                  + bundle_adjuster rounds -> WS/sparse/0
// Data flows one way; a stage only reads what earlier stages wrote.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "db/database.h"
#include "global/global_mapper.h"
#include "matcher/alignment.h"
#include "matcher/anchors.h"
#include "matcher/dense_matcher.h"
#include "matcher/guided.h"
#include "matcher/keypoint_adjustment.h"
#include "matcher/refinement.h"
#include "matcher/sampling.h"
#include "sfm/colmap_runner.h"
#include "sfm/model_carry.h"
#include "sfm/model_io.h"
#include "sfm/keypoint_merging.h"
#include "sfm/pairing.h"
#include "sfm/two_view_geometry.h"

namespace rgm {

// ---- images and cameras ----

struct ImageReaderOptions {
  std::string camera_model = "SIMPLE_RADIAL";  // a COLMAP camera model name
  bool single_camera = false;                  // one camera for all images
  bool single_camera_per_folder = false;       // one camera per sub-folder
  bool single_camera_per_image = false;        // one camera per image: the default anyway (COLMAP's flag, checked
                                               // against the other two)
  std::string camera_params;                   // "f,cx,cy,k": fixed parameters (then prior_focal_length = 1)
  double default_focal_length_factor = 1.2;    // f = factor * max(w, h) without EXIF

  // Each bad value a UserError naming its --ImageReader.* flag; commands
  // call it after parsing, ImportImages again.
  void Check() const;
};

struct ImportStats {
  int images_total = 0;
  int images_added = 0;
  int cameras_added = 0;
  int exif_focal = 0;  // images whose focal length came from EXIF
  int gps_priors = 0;  // images whose EXIF GPS position went in as a prior
};

// Images smaller than this on a side are refused (UserError naming the file):
// too small for the network's coarsest scale and for refinement windows.
constexpr int kMinImageSide = 32;
void RequireMatchableSize(const std::string& path, const cv::Size& size);

// Adds every image of the folder (recursively, sorted by name) that the
// database does not hold yet, with its camera; all in one transaction.
// Images already in the database (e.g. from colmap feature_extractor) are
// reused with their cameras.
ImportStats ImportImages(Database& database, const std::string& image_path, const ImageReaderOptions& options);

// ---- matching ----

// Where a pair's matches are placed (measured: docs/ACCURACY.md).
enum class KeypointSource {
  kAnchored,  // fixed corners per image; the flow looked up there, refined, snapped to the other image's corners
  kSampled,   // DKM-balanced samples of each pair, refined, merged into cell keypoints
};
const ChoiceTable<KeypointSource>& KeypointSourceChoices();  // "anchored", "sampled"

struct MatchStageOptions {
  PairingOptions pairing;
  KeypointSource keypoints = KeypointSource::kAnchored;
  SamplingOptions sampling;        // kSampled
  AnchorOptions anchors;           // kAnchored
  RefinementOptions refinement;    // both
  AlignmentOptions alignment;      // kAnchored: weak pairs aligned and matched again
  GuidedOptions guided;            // kAnchored: the second pass through third images
  KeypointAdjustmentOptions adjustment;  // tracks' keypoints refined against one reference view
  KeypointMergeOptions merge;              // cell merging of sampled (and unsnapped) locations
  bool overwrite_keypoints = false;  // replace keypoints/matches that are already in the database
  // --ImageReader.mask_path: the mask of image NAME at DIR/NAME.png
  // (matcher/masks.h), every image's checked before matching; no keypoint
  // and no match end on its black pixels (anchors, samples, refinement,
  // guided rounds, alignment's features and results).
  std::string mask_path;
  std::string cache_path;            // raw per-pair matches (default: DATABASE.rgm-cache)
  // A shard of a batch run (shard_count > 1): only the pairs k of the pair
  // list with k % shard_count == shard_index are matched, into the shard
  // file (the match cache's format; resumes like it); the database is only
  // read, and nothing else of the stage runs.
  int shard_index = 0, shard_count = 1;
  std::string shard_path;  // default: DATABASE.shard-I-of-N
  // Merging: the files of every shard, checked (same settings, same pair
  // list, each index once, complete) and read into the match cache before
  // the rest of the stage, which then matches nothing and writes keypoints
  // and matches in one transaction as a single-machine run does.
  std::vector<std::string> merge_shard_paths;

  // Every option of the stage (pairing, sampling, keypoints, refinement,
  // alignment, guided rounds, adjustment, merging, shards), each bad value a
  // UserError naming its flag; commands call it after parsing, RunMatchStage
  // again.
  void Check() const;
};

// DATABASE.shard-I-of-N
std::string DefaultShardPath(const std::string& database_path, int shard_index, int shard_count);

// A pair weak after the first pass, as alignment found and left it.
struct WeakPairRecord {
  std::string name1, name2;
  int support = 0;          // the first pass's (and guided rounds') fundamental-matrix inliers
  // The best path through one third image k: max over k of min(support(i, k),
  // support(k, j)), known before alignment runs.
  int third_image_support = 0;
  int aligned_support = -1;  // of what alignment made (-1: nothing)
  bool improved = false;     // its matches replaced the first pass's
  bool cached = false;       // read from the match cache, not aligned in this run
  double seconds = 0;
};

struct MatchStats {
  std::string pairing;     // the pairing mode the run used (--match_type auto resolved)
  int pairs_total = 0;
  int pairs_matched = 0;   // matched in this run
  int pairs_cached = 0;    // found in the cache from an earlier run (or in the merged shards)
  int64_t raw_matches = 0;
  // Of the correspondences refined in this run: looked up (or sampled),
  // passing the refinement's checks, snapped to an anchor.
  int64_t refinement_input = 0;
  int64_t refinement_kept = 0;
  int64_t snapped = 0;
  int pairs_weak = 0;      // first pass under --Alignment.min_support (matched in this run)
  int pairs_aligned = 0;   // of those, aligned or seeded matches kept (more support)
  std::vector<WeakPairRecord> weak_pairs;
  int64_t guided_proposed = 0;
  int64_t guided_verified = 0;
  int64_t keypoints_moved = 0;
  int64_t matches_rechecked_out = 0;  // dropped by the re-check after keypoint adjustment
  int64_t masked_out = 0;  // anchors and match ends on masked pixels, dropped
  int64_t keypoints = 0;
  int64_t matches = 0;
  double mean_track_length = 0;
  double mean_snap_distance = 0;
  double seconds_matching = 0;
};

MatchStats RunMatchStage(Database& database, const std::string& image_path, DenseMatcherInterface& matcher,
                         const MatchStageOptions& options);
// The matcher's options as the match stage runs it: refined at full
// resolution where its keypoints are anchored and refinement is on.
DenseMatcherOptions MatcherOptionsFor(const MatchStageOptions& stage, DenseMatcherOptions matcher);

// ---- verification ----

struct VerifyStageOptions {
  TwoViewGeometryOptions geometry;
  bool overwrite = false;  // re-verify pairs that already have a geometry
  int threads = 0;
  // After verification: the view graph's triangle check (global/view_graph.h,
  // as the global path does it) run on every verified pair, and the pairs whose
  // relative rotation contradicts most of their triangles through third images
  // left out of two_view_geometries (written with no inliers), so that a pair
  // matched on repeated structure does not reach the mapper.
  bool cycle_check = false;
  double max_cycle_error_deg = 5.0;  // a triangle whose rotations compose to more than this is inconsistent

  // Each bad value a UserError naming its flag; commands call it after
  // parsing, RunVerifyStage again.
  void Check() const;
};

struct VerifyStats {
  int pairs_total = 0;
  int pairs_verified = 0;  // in this run
  int pairs_skipped = 0;   // verified earlier
  std::map<int, int> configs;  // config -> pairs
  int64_t inlier_matches = 0;
  int pairs_cycle_dropped = 0;  // left out by the cycle check
};

VerifyStats RunVerifyStage(Database& database, const VerifyStageOptions& options);

// ---- mapping ----

enum class MapperType {
  kIncremental,  // colmap mapper + bundle_adjuster
  kGlobal,       // the pose graph (global/global_mapper.h) + point_triangulator + bundle_adjuster
  kGlomap,       // COLMAP 4's global_mapper (GLOMAP), on a copy of the database
};
const ChoiceTable<MapperType>& MapperTypeChoices();

struct MapStageOptions {
  // The global path by default: with one camera, on the nine development
  // scenes and the rendered courtyard it is at or above colmap's incremental
  // mapper (AUC@5 +0.0 to +0.2, the courtyard +0.9, on the same databases;
  // with a camera per image 0.1-0.2 below on three, up to 14.7 above on
  // the others), and on repeated facades, where the incremental mappers
  // build a complete-looking wrong model (the courtyard at 3072 x 2048:
  // AUC@5 43.6 against 98.9), it is right (docs/GLOBAL_PATH.md).
  MapperType type = MapperType::kGlobal;
  ColmapOptions colmap;         // the binary, its log, --Mapper.* and --BundleAdjustment.* passed through
  GlobalMapperOptions global;   // kGlobal: the pose graph before colmap triangulates
  // kIncremental: run colmap bundle_adjuster on the largest model. Off: colmap
  // mapper ends with its own global bundle adjustment (after retriangulation),
  // and the second one changed reconstruction AUC@5 by at most 0.02 on the
  // three development scenes (BENCHMARKS.md) for 1.3-4.1 s.
  bool bundle_adjust = false;
  // > 0: a second pass on the largest model, colmap point_triangulator (merge,
  // complete, filter at this many px) + bundle_adjuster. Measured to bring
  // little on the development scenes (docs/ACCURACY.md), so off.
  double retriangulation_max_error = 0;
  // A workspace whose model lacks images of the database (added since, or
  // not registered then) extends that model: colmap mapper --input_path
  // registers them into it, whatever the type (the model's observations
  // carried first onto the keypoints the match stage wrote again, each to
  // the nearest within carry_max_shift_px). On: the collection mapped again
  // from scratch.
  bool from_scratch = false;
  double carry_max_shift_px = 2.0;

  // Each bad value a UserError naming its flag; also finds colmap and asks it
  // for the names of the options passed through (`colmap mapper -h`, or
  // point_triangulator's on the global path, `colmap bundle_adjuster -h`).
  // Commands call it after parsing, RunMapStage again.
  void Check() const;
};

// What a map stage that extended the workspace's model did.
struct GrowthStats {
  bool extended = false;
  int images_before = 0;          // registered in the model it started from
  int images_to_add = 0;          // in the database, not in that model
  int images_added = 0;           // of those, registered
  std::vector<std::string> not_registered;  // of those, the names left out
  CarryStats carry;               // the old observations onto the new keypoints
  PoseChange old_poses;           // how far the old images moved
};

struct MapStats {
  int num_models = 0;
  GrowthStats growth;
  ModelSummary summary;  // of WS/sparse/0 (the largest model)
  double seconds_mapper = 0;
  double seconds_bundle_adjuster = 0;
};

// The options passed to colmap mapper: `given` (--Mapper.* of the command
// line) and, where not given, rgm's defaults, each measured (their comments in
// pipeline/map_stage.cc). Some depend on the database's image count; a
// database that does not exist is a UserError naming it.
std::map<std::string, std::string> MapperOptionsFor(const std::string& database_path,
                                                    const std::map<std::string, std::string>& given);

// Incremental: colmap mapper into WS/sparse, the largest model renamed to
// WS/sparse/0, then colmap bundle_adjuster on it in place. Global: the pose
// graph (options.global) and triangulation into WS/sparse/0. Either way the
// model in use is replaced only by a complete one.
// UserError naming the database and the colmap when the database is in
// COLMAP 4's schema (frames, rigs) and the colmap is 3.x, which fails inside
// with "SQL logic error". The commands check it before any work: rgm
// reconstruct before matching, rgm map before it makes its workspace.
void RequireColmapReadsSchema(const Database& database, const ColmapOptions& colmap);
// Starts, in the background, the colmap runs the map stage will ask first:
// `colmap help` (its version: the new database's schema) and `-h` of each
// command the stage's type runs (their option names). COLMAP 4.2 takes
// 0.2 s for the one and 0.12 s for each other here, which the run otherwise
// waits for; colmap 3.8 0.01-0.02 s. Their outputs are kept on disk between
// runs (sfm/colmap_runner.cc, under $RGM_CACHE_DIR or ~/.cache/rgm), so
// only a binary's first run asks.
void PrefetchMapStageHelp(const MapStageOptions& options);
MapStats RunMapStage(const std::string& database_path, const std::string& image_path,
                     const std::string& workspace_path, const MapStageOptions& options);

}  // namespace rgm
