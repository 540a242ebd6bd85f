#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <map>
#include <memory>
#include <optional>
#include <cstdio>
#include <sstream>

#include "pipeline/match_cache.h"
#include "pipeline/stages.h"
#include "util/hash.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/lru_cache.h"
#include "util/profile.h"
#include "util/progress.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

// Every image of the database checked before any matching: readable, of the
// size its camera says, and its content as the cache last saw it. A changed
// image's cached pairs are forgotten (MatchCache); when its size changed, its
// own camera is made again for the new size (a camera shared with other
// images is an error). Returns a digest of all fingerprints, in order.
std::string CheckImages(Database& db, const std::vector<Image>& images, const std::string& image_path,
                        MatchCache& cache, bool read_only) {
  ProfileScope scope("match/0 check images");
  std::map<int64_t, int> camera_users;
  for (const Image& im : images) ++camera_users[im.camera_id];
  uint64_t digest = kFnvOffset;
  int changed = 0, dropped = 0, decoded = 0;
  ProgressBar bar("checking images", static_cast<int64_t>(images.size()), "images");
  for (const Image& im : images) {
    const std::string path = (fs::path(image_path) / im.name).string();
    std::error_code ec;
    if (!fs::exists(path, ec)) {
      RGM_USER_ERROR << path << ": image file does not exist, but the database " << db.path() << " holds '" << im.name
                     << "' (removed, renamed, or the wrong --image_path?)";
    }
    const std::string fingerprint = FileFingerprint(path);
    digest = Fnv1aField(Fnv1aField(digest, im.name), fingerprint);
    const auto seen = cache.ReadImageRecord(im.name);
    if (seen && seen->fingerprint == fingerprint) {
      bar.Advance();
      continue;
    }
    // New to the cache, or changed: decoded in full (a damaged file fails here, before any matching).
    const cv::Size size = ReadImageSize(path);
    RequireMatchableSize(path, size);
    ++decoded;
    Camera camera = db.ReadCamera(im.camera_id);
    if (camera.width != size.width || camera.height != size.height) {
      if (read_only) {
        RGM_USER_ERROR << path << ": is " << size.width << "x" << size.height << " but its camera " << im.camera_id
                       << " is " << camera.width << "x" << camera.height << "; shards and merges only read the "
                       << "database: run rgm match (or database_creator) on it first";
      }
      if (camera_users[im.camera_id] > 1) {
        RGM_USER_ERROR << path << ": is " << size.width << "x" << size.height << " but its camera " << im.camera_id
                       << ", shared with " << camera_users[im.camera_id] - 1 << " other images, is " << camera.width
                       << "x" << camera.height << " (a replaced file?); images of one camera must have one size";
      }
      // The focal length scaled with the image, the principal point at its centre.
      const double focal = camera.MeanFocalLength() * std::max(size.width, size.height) /
                           std::max<int64_t>(1, std::max(camera.width, camera.height));
      Camera updated = MakeCamera(camera.model_id, size.width, size.height, focal);
      updated.camera_id = camera.camera_id;
      updated.prior_focal_length = false;
      db.UpdateCamera(updated);
      LOG_WARN << path << ": is now " << size.width << "x" << size.height << " (its camera was " << camera.width << "x"
               << camera.height << "): camera " << camera.camera_id << " made again for the new size";
    }
    const int deleted = cache.UpdateImageRecord(im.name, {fingerprint, size.width, size.height});
    if (seen) {
      ++changed;
      dropped += deleted;
      LOG_INFO << im.name << ": the file changed since it was matched; its " << deleted << " cached pairs are matched again";
    }
    bar.Advance();
  }
  bar.Finish();
  if (changed > 0) LOG_INFO << changed << " images changed since the last run (" << dropped << " cached pairs dropped)";
  if (decoded > 0) LOG_INFO << decoded << " images read in full for the first time or after a change";
  return Hex16(digest);
}

std::string SamplingFingerprint(const SamplingOptions& s) {
  std::ostringstream out;
  out << "n=" << s.num_matches << " minc=" << s.min_certainty << " sat=" << s.certainty_saturation
      << " bal=" << s.balanced << " bw=" << s.kde_bandwidth << " exp=" << s.expansion << " iso=" << s.isolated_density
      << " lattice=" << s.lattice_step << " seed=" << s.seed;
  return out.str();
}

std::string RefinementFingerprint(const RefinementOptions& r) {
  if (!r.enabled) return "refine=0";
  std::ostringstream out;
  out << "refine=1 win=" << r.window << " lev=" << r.levels << " it=" << r.max_iterations << " eps=" << r.epsilon
      << " aff=" << r.affine << " fb=" << r.max_fb_error << " ncc=" << r.min_ncc << " eig=" << r.min_eigenvalue
      << " shift=" << r.max_shift << " keep=" << r.keep_unrefined << "/" << r.unrefined_score_factor;
  return out.str();
}

std::string AnchorFingerprint(const AnchorOptions& a) {
  std::ostringstream out;
  out << "anchors n=" << a.max_keypoints << " q=" << a.quality_level << " d=" << a.min_distance << " b=" << a.block_size
      << " sub=" << a.subpixel << " snap=" << a.snap_radius << " minc=" << a.min_certainty
      << " unsnapped=" << a.keep_unsnapped;
  return out.str();
}

std::string GuidedFingerprint(const GuidedOptions& g) {
  std::ostringstream out;
  out << "guided=" << g.enabled << " rounds=" << g.rounds << " nb=" << g.min_neighbours << " r=" << g.neighbour_radius;
  return out.str();
}

// Full-resolution grey pyramids for refinement, least recently used dropped
// beyond a byte budget (exhaustive matching revisits each image often).
class RefinementImageCache {
 public:
  RefinementImageCache(int levels, int64_t budget_bytes)
      : levels_(levels), cache_(budget_bytes, [](const RefinementImage& image) { return static_cast<int64_t>(image.bytes()); }) {}
  // The prepared image `index`, made from load() when not kept.
  std::shared_ptr<const RefinementImage> Get(int index, const std::function<cv::Mat()>& load) {
    return cache_.Get(index, [&] { return RefinementImage(load(), levels_); });
  }

 private:
  int levels_;
  LruCache<int, RefinementImage> cache_;
};

// What a shard file records beside its pairs, checked by the merge.
constexpr const char* kShardKey = "shard";           // "I/N"
constexpr const char* kShardSettingsKey = "shard_settings";
constexpr const char* kShardPairsKey = "shard_pair_list";  // count/digest of the whole pair list
constexpr const char* kShardCompleteKey = "shard_complete";

// Every shard checked against this run before anything is copied; then their
// pairs read into `cache`. Returns the number of pairs copied.
int MergeShards(const std::vector<std::string>& paths, const SettingsKey& settings, const std::string& pair_list,
                const std::vector<std::pair<int, int>>& pairs, const std::vector<std::string>& names,
                MatchCache& cache) {
  const int n = static_cast<int>(paths.size());
  std::vector<std::unique_ptr<MatchCache>> shards(n);
  std::vector<std::string> by_index(n);
  for (const std::string& path : paths) {
    std::error_code ec;
    if (!fs::is_regular_file(path, ec)) RGM_USER_ERROR << path << ": shard file does not exist";
    auto shard = std::make_unique<MatchCache>(path, settings);
    const std::string id = shard->ReadState(kShardKey);
    int index = -1, count = -1;
    if (std::sscanf(id.c_str(), "%d/%d", &index, &count) != 2) {
      RGM_USER_ERROR << path << ": not a shard file of rgm match --Shard.index/--Shard.count";
    }
    if (count != n) {
      RGM_USER_ERROR << path << ": is shard " << index << " of " << count << ", but " << n << " shard files were given";
    }
    if (!by_index[index].empty()) {
      RGM_USER_ERROR << path << ": is shard " << index << " of " << count << " again (also " << by_index[index] << ")";
    }
    if (!settings.Matches(shard->ReadState(kShardSettingsKey))) {
      RGM_USER_ERROR << path << ": was matched with other settings than this merge:\n  shard: "
                     << shard->ReadState(kShardSettingsKey) << "\n  merge: " << settings.now;
    }
    if (shard->ReadState(kShardPairsKey) != pair_list) {
      RGM_USER_ERROR << path << ": was made for another pair list (" << shard->ReadState(kShardPairsKey)
                     << ", this merge: " << pair_list << "): other images or --match_type";
    }
    if (shard->ReadState(kShardCompleteKey) != "1") {
      RGM_USER_ERROR << path << ": shard " << index << " of " << count << " is not complete (killed? run it again)";
    }
    by_index[index] = path;
    shards[index] = std::move(shard);
  }
  // Every pair in its shard, read before anything is written.
  std::vector<std::vector<Correspondence>> matches(pairs.size());
  for (size_t k = 0; k < pairs.size(); ++k) {
    const int index = static_cast<int>(k % n);
    auto m = shards[index]->Read(names[pairs[k].first], names[pairs[k].second]);
    if (!m) {
      RGM_USER_ERROR << by_index[index] << ": lacks the pair " << names[pairs[k].first] << " - "
                     << names[pairs[k].second] << " of its share";
    }
    matches[k] = std::move(*m);
  }
  for (size_t k = 0; k < pairs.size(); ++k) cache.Write(names[pairs[k].first], names[pairs[k].second], matches[k]);
  LOG_INFO << "merged " << pairs.size() << " pairs from " << n << " shards";
  return static_cast<int>(pairs.size());
}

// The workspace's precision, in its match cache (DB.rgm-cache).
constexpr const char* kPrecisionKey = "precision";

// Step 0: --Matcher.precision auto is bfloat16 on a CPU with it and float32
// on one without; the matches differ (BENCHMARKS.md), so a workspace keeps
// one: the first run or shard records its choice, and every later shard,
// merge and rerun left on auto adopts it, saying so. A precision the user
// chose is kept, with a warning where the workspace's matches were made in
// the other (those are matched again).
void SettlePrecision(DenseMatcherInterface& matcher, const std::string& main_cache_path) {
  const std::string mine = matcher.PrecisionName();
  if (mine.empty()) return;
  std::string recorded;
  {
    MatchCache main(main_cache_path, {});
    recorded = main.WriteStateOnce(kPrecisionKey, mine);
  }
  if (recorded == mine) return;
  if (matcher.AdoptPrecision(recorded)) {
    LOG_INFO << "precision: " << recorded << ", as this workspace's first run recorded (" << main_cache_path
             << "); on its own this machine would use " << mine;
  } else {
    LOG_WARN << "precision: " << mine << " (--Matcher.precision), but this workspace's matches were made in "
             << recorded << " (" << main_cache_path << "): they are matched again";
  }
}

// The match cache's key of a pair's aligned matches (beside its first-pass
// row), by the alignment settings they were made with.
std::string AlignedKey(const std::string& name2, const PairAligner& aligner) {
  return name2 + "\t(aligned " + Hex16(Fnv1aField(kFnvOffset, aligner.Fingerprint())) + ")";
}

// Step 2f: every pair whose matches so far (first pass and guided rounds)
// have less support than --Alignment.min_support gets hypotheses, is matched
// aligned and keeps the aligned matches where they have more support. The
// aligned matches are cached beside the pair's row; they are reused only when
// that row was too (a re-matched pair is aligned again).
void AlignWeakPairs(const std::vector<std::pair<int, int>>& pairs, const std::vector<std::string>& names,
                    const std::function<std::shared_ptr<const RefinementImage>(int)>& image,
                    const std::function<cv::Mat(int)>& read, DenseMatcherInterface& matcher, PairAligner& aligner,
                    const std::vector<AnchorPoints>& anchors, const MatchStageOptions& o, MatchCache& cache,
                    const std::vector<char>& matched_now, std::vector<PairCorrespondences>* raw, MatchStats* stats) {
  Timer timer;
  std::vector<size_t> weak;
  for (size_t k = 0; k < pairs.size(); ++k) {
    if (GeometricSupport((*raw)[k].matches, o.alignment.support_max_error) < o.alignment.min_support) weak.push_back(k);
  }
  if (weak.empty()) return;
  ProgressBar bar("aligning weak pairs", static_cast<int64_t>(weak.size()), "pairs");
  int reused = 0;
  for (size_t k : weak) {
    const auto [i, j] = pairs[k];
    ++stats->pairs_weak;
    std::vector<Correspondence>& matches = (*raw)[k].matches;
    const int support = GeometricSupport(matches, o.alignment.support_max_error);
    std::optional<std::vector<Correspondence>> aligned;
    if (!matched_now[k]) aligned = cache.Read(names[i], AlignedKey(names[j], aligner));
    std::string how;
    if (aligned) {
      ++reused;
      how = "cached";
    } else {
      const AlignedPairResult r = AlignWeakPair(matcher, aligner, {names[i], read(i)}, {names[j], read(j)}, matches,
                                                anchors[i], anchors[j], *image(i), *image(j), o.anchors, o.refinement);
      aligned = r.aligned_by.empty() ? std::vector<Correspondence>() : r.matches;
      how = r.aligned_by + " hypothesis, " + std::to_string(r.aligned_inliers) + " inliers";
      cache.Write(names[i], AlignedKey(names[j], aligner), *aligned);
    }
    const int aligned_support = GeometricSupport(*aligned, o.alignment.support_max_error);
    if (aligned_support > support) {
      matches = std::move(*aligned);
      ++stats->pairs_aligned;
      LOG_INFO << names[i] << " - " << names[j] << ": aligned (" << how << "): support " << support << " -> "
               << aligned_support << ", " << matches.size() << " matches";
    }
    bar.Advance(1, names[i] + " - " + names[j]);
  }
  bar.Finish();
  LOG_INFO << "alignment: " << weak.size() << " of " << pairs.size() << " pairs weak after the first pass and the "
           << "guided rounds (support under " << o.alignment.min_support << "), " << stats->pairs_aligned
           << " matched better aligned" << (reused > 0 ? " (" + std::to_string(reused) + " from the cache)" : "")
           << ", in " << FormatDuration(timer.ElapsedSeconds());
}

}  // namespace

std::string DefaultShardPath(const std::string& database_path, int shard_index, int shard_count) {
  return database_path + ".shard-" + std::to_string(shard_index) + "-of-" + std::to_string(shard_count);
}

const ChoiceTable<KeypointSource>& KeypointSourceChoices() {
  static const ChoiceTable<KeypointSource> table = {{"anchored", KeypointSource::kAnchored},
                                                    {"sampled", KeypointSource::kSampled}};
  return table;
}

void CheckMatchStageOptions(const MatchStageOptions& o) {
  const RefinementOptions& r = o.refinement;
  CheckOption(r.window >= 3 && r.window % 2 == 1, "Refinement.window", r.window, "must be odd and at least 3");
  CheckOption(r.levels >= 1 && r.levels <= 6, "Refinement.levels", r.levels, "must be 1 to 6");
  CheckOption(r.max_iterations >= 1, "Refinement.max_iterations", r.max_iterations, "must be at least 1");
  CheckOption(r.max_fb_error > 0, "Refinement.max_fb_error", r.max_fb_error, "must be positive");
  CheckOption(r.min_ncc >= -1 && r.min_ncc <= 1, "Refinement.min_ncc", r.min_ncc, "must be in [-1, 1]");
  CheckOption(r.min_eigenvalue >= 0, "Refinement.min_eigenvalue", r.min_eigenvalue, "must not be negative");
  CheckOption(r.max_shift > 0, "Refinement.max_shift", r.max_shift, "must be positive");
  CheckOption(r.unrefined_score_factor > 0 && r.unrefined_score_factor <= 1, "Refinement.unrefined_score_factor",
          r.unrefined_score_factor, "must be in (0, 1]");
  const AnchorOptions& a = o.anchors;
  CheckOption(a.max_keypoints > 0, "Anchors.max_keypoints", a.max_keypoints, "must be positive");
  CheckOption(a.quality_level > 0 && a.quality_level < 1, "Anchors.quality_level", a.quality_level, "must be in (0, 1)");
  CheckOption(a.min_distance >= 0, "Anchors.min_distance", a.min_distance, "must not be negative");
  CheckOption(a.snap_radius > 0, "Anchors.snap_radius", a.snap_radius, "must be positive");
  CheckOption(a.min_certainty == -1 || (a.min_certainty >= 0 && a.min_certainty <= 1), "Anchors.min_certainty",
          a.min_certainty, "must be in [0, 1] (or -1: the model's threshold)");
  CheckOption(o.guided.rounds >= 1, "Guided.rounds", o.guided.rounds, "must be at least 1");
  CheckOption(o.guided.min_neighbours >= 3, "Guided.min_neighbours", o.guided.min_neighbours, "must be at least 3");
  CheckOption(o.guided.neighbour_radius > 0, "Guided.neighbour_radius", o.guided.neighbour_radius, "must be positive");
  CheckOption(o.adjustment.max_move > 0, "KeypointAdjustment.max_move", o.adjustment.max_move, "must be positive");
  CheckOption(o.image_cache_mb >= 0, "Refinement.image_cache_mb", o.image_cache_mb, "must not be negative");
  const AlignmentOptions& al = o.alignment;
  CheckOption(al.min_support >= 0, "Alignment.min_support", al.min_support, "must not be negative");
  CheckOption(al.max_features >= 8, "Alignment.max_features", al.max_features, "must be at least 8");
  CheckOption(al.feature_image_size >= 64, "Alignment.feature_image_size", al.feature_image_size, "must be at least 64");
  CheckOption(al.min_inliers >= 4, "Alignment.min_inliers", al.min_inliers, "must be at least 4");
  CheckOption(al.max_hypotheses >= 1, "Alignment.max_hypotheses", al.max_hypotheses, "must be at least 1");
  // What the structs' own checks cover beyond these (a programmer's error if reached).
  AnchorOptions resolved = a;
  if (resolved.min_certainty < 0) resolved.min_certainty = 0.5;
  RGM_CHECK(r.Check() && resolved.Check() && o.guided.Check() && o.adjustment.Check() && al.Check())
      << "match stage options";
}

MatchStats RunMatchStage(Database& db, const std::string& image_path, DenseMatcherInterface& matcher,
                         const MatchStageOptions& given) {
  // Thresholds left to the matcher (-1) take its calibrated one.
  MatchStageOptions o = given;
  if (o.anchors.min_certainty < 0) o.anchors.min_certainty = matcher.CertaintyThreshold();
  if (o.sampling.min_certainty < 0) o.sampling.min_certainty = matcher.CertaintyThreshold();
  const std::vector<Image> images = db.ReadAllImages();
  if (images.empty()) RGM_USER_ERROR << db.path() << ": the database holds no images (run rgm database_creator first)";
  CheckMatchStageOptions(o);
  std::vector<std::string> names;
  for (const Image& im : images) names.push_back(im.name);
  const bool anchored = o.keypoints == KeypointSource::kAnchored;
  const bool sharded = o.shard_count > 1, merging_shards = !o.merge_shard_paths.empty();
  const std::string shard_path =
      o.shard_path.empty() ? DefaultShardPath(db.path(), o.shard_index, o.shard_count) : o.shard_path;
  // A shard keeps its pairs in its own file, in the cache's format.
  const std::string cache_path =
      sharded ? shard_path : o.cache_path.empty() ? db.path() + ".rgm-cache" : o.cache_path;
  // Alignment (anchored keypoints only) changes which matches a weak pair gets.
  const bool aligning = anchored && o.alignment.enabled && matcher.MatchesAnyImage();
  PairAligner aligner(o.alignment);
  // Step 0: the precision this workspace's matches are made in, then what
  // else changes them (never threads or paths: shards on other machines and
  // reruns elsewhere share the key).
  const std::string main_cache_path = o.cache_path.empty() ? db.path() + ".rgm-cache" : o.cache_path;
  SettlePrecision(matcher, main_cache_path);
  // A pair's row holds its first pass: alignment (after the guided rounds)
  // keys its own rows (AlignedKey) and the database's record.
  const std::string stage_part = " | " + (anchored ? AnchorFingerprint(o.anchors) : SamplingFingerprint(o.sampling)) +
                                 " | " + RefinementFingerprint(o.refinement);
  const SettingsKey settings{matcher.Fingerprint() + stage_part, LegacyResultPart(matcher.Describe() + stage_part)};
  MatchCache cache(cache_path, settings);
  const std::string images_digest = CheckImages(db, images, image_path, cache, sharded || merging_shards);
  const auto read = [&](int index) {
    ProfileScope scope("match/0 read images");
    return ReadImage((fs::path(image_path) / names[index]).string());
  };
  // Retrieval: a global descriptor per image from the matcher's own features.
  cv::Mat descriptors;
  if (o.pairing.mode == PairingMode::kRetrieval) {
    ProfileScope scope("match/retrieval descriptors");
    Timer retrieval_timer;
    ProgressBar retrieval_bar("retrieval features", static_cast<int64_t>(names.size()), "images");
    std::vector<cv::Mat> local(names.size());
    for (size_t i = 0; i < names.size(); ++i) {
      local[i] = matcher.LocalFeatures({names[i], read(static_cast<int>(i))});
      retrieval_bar.Advance(1, names[i]);
    }
    retrieval_bar.Finish();
    descriptors = GlobalDescriptors(local, o.pairing.retrieval);
    LOG_INFO << "retrieval: global descriptors of " << names.size() << " images in "
             << FormatDuration(retrieval_timer.ElapsedSeconds());
  }
  const auto pairs = MakePairs(names, o.pairing, descriptors.empty() ? nullptr : &descriptors);
  if (o.pairing.mode == PairingMode::kRetrieval) {
    // The list in COLMAP's match-list format, for inspection or reuse (--match_type pairs).
    const std::string list_path = db.path() + ".retrieval-pairs.txt";
    {
      std::ofstream list(list_path + ".tmp");
      for (const auto& [i, j] : pairs) list << names[i] << " " << names[j] << "\n";
      if (!list) RGM_USER_ERROR << list_path << ".tmp: cannot write the retrieval pairs";
    }
    fs::rename(list_path + ".tmp", list_path);
    LOG_INFO << "retrieval: pairs written to " << list_path;
    LOG_INFO << "retrieval: " << pairs.size() << " pairs (" << o.pairing.retrieval.num_neighbors
             << " most similar images each, " << o.pairing.retrieval.sequential_neighbors << " sequential) of "
             << names.size() * (names.size() - 1) / 2 << " exhaustive";
  }
  MatchStats stats;
  stats.pairs_total = static_cast<int>(pairs.size());

  // What the keypoints in the database were made with: the settings, then
  // the images and pairs. Same settings with images added or changed: the
  // new pairs are matched and the keypoints and matches made again.
  std::ostringstream fp;
  if (aligning) fp << " | " << aligner.Fingerprint();
  fp << " | " << GuidedFingerprint(o.guided) << " | adjust=" << o.adjustment.enabled << "/" << o.adjustment.max_move
     << "/" << o.adjustment.min_neighbours << "/" << o.adjustment.neighbour_radius << " | cell=" << o.merge.cell_size
     << " max=" << o.merge.max_keypoints;
  const SettingsKey settings_state = settings.Then(fp.str());
  uint64_t pair_digest = kFnvOffset;
  for (const auto& [i, j] : pairs) pair_digest = Fnv1aField(Fnv1aField(pair_digest, names[i]), names[j]);
  std::ostringstream pair_list;
  pair_list << pairs.size() << "/" << Hex16(pair_digest);
  std::ostringstream pairs_part;
  pairs_part << " | pairs=" << pairs.size() << "/" << std::hex << pair_digest << std::dec << " images=" << images_digest;
  const SettingsKey fingerprint = settings_state.Then(pairs_part.str());
  if (sharded) {
    cache.WriteState(kShardKey, std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count));
    cache.WriteState(kShardSettingsKey, settings.now);
    cache.WriteState(kShardPairsKey, pair_list.str());
  }
  // The shards checked and read in before the database is looked at.
  if (merging_shards) MergeShards(o.merge_shard_paths, settings, pair_list.str(), pairs, names, cache);

  int64_t images_with_keypoints = 0;
  for (const Image& im : images) images_with_keypoints += db.ExistsKeypoints(im.image_id) ? 1 : 0;
  bool replace = o.overwrite_keypoints;
  if (images_with_keypoints > 0 && !o.overwrite_keypoints && !sharded) {
    if (fingerprint.Matches(cache.ReadState("merged"))) {
      LOG_INFO << "matching already complete for these settings (" << db.NumMatchedPairs()
               << " matched pairs in the database); nothing to do";
      stats.pairs_cached = stats.pairs_total;
      return stats;
    }
    // "merging" is written just before the database commit: a run killed
    // around the commit left the database either way, and is merged again.
    if (settings_state.Matches(cache.ReadState("merged_settings")) || settings_state.Begins(cache.ReadState("merging"))) {
      LOG_INFO << "images or pairs differ from the last run with these settings: the new pairs are matched, then the "
                  "keypoints and matches of every image written again (two-view geometries are recomputed)";
      replace = true;
    } else if (cache.ReadState("merged").empty()) {
      RGM_USER_ERROR << db.path() << ": " << images_with_keypoints
                     << " images have keypoints that rgm did not write (colmap feature_extractor?) or whose match "
                        "cache " << cache_path << " is gone; pass --overwrite_keypoints 1 to replace them and their "
                        "matches";
    } else {
      RGM_USER_ERROR << db.path() << ": the keypoints of " << images_with_keypoints
                     << " images were written by an earlier rgm run with other matching settings; pass "
                        "--overwrite_keypoints 1 to replace them and their matches (or use another database)";
    }
  }

  // Dense matching of every pair not in the cache.
  std::vector<PairCorrespondences> raw(pairs.size());
  std::vector<size_t> todo;
  for (size_t k = 0; k < pairs.size(); ++k) {
    raw[k].image1 = pairs[k].first;
    raw[k].image2 = pairs[k].second;
    if (sharded && static_cast<int>(k % o.shard_count) != o.shard_index) continue;  // another shard's
    if (auto cached = cache.Read(names[pairs[k].first], names[pairs[k].second])) {
      raw[k].matches = std::move(*cached);
      ++stats.pairs_cached;
    } else {
      todo.push_back(k);
    }
  }
  const size_t share = sharded ? todo.size() + stats.pairs_cached : pairs.size();
  if (sharded) {
    LOG_INFO << "shard " << o.shard_index << " of " << o.shard_count << ": " << share << " of " << pairs.size()
             << " pairs, into " << shard_path;
    stats.pairs_total = static_cast<int>(share);
  }
  if (stats.pairs_cached > 0) LOG_INFO << "resuming: " << stats.pairs_cached << " of " << share << " pairs already matched";
  LOG_INFO << "matcher: " << matcher.Describe();
  LOG_INFO << "keypoints: " << ChoiceName(KeypointSourceChoices(), o.keypoints) << "; refinement: " << RefinementFingerprint(o.refinement);
  RefinementImageCache prepared(o.refinement.levels, static_cast<int64_t>(o.image_cache_mb) << 20);

  // Anchors of every image, made once (deterministic: a rerun finds the same).
  std::vector<Keypoints> anchors;
  if (anchored) {
    Timer anchor_timer;
    ProgressBar anchor_bar("anchors", static_cast<int64_t>(images.size()), "images");
    anchors.resize(images.size());
    int64_t total = 0;
    for (size_t i = 0; i < images.size(); ++i) {
      const auto image = prepared.Get(static_cast<int>(i), [&] { return read(static_cast<int>(i)); });
      ProfileScope scope("match/1 anchors");
      anchors[i] = DetectAnchors(*image, o.anchors);
      total += static_cast<int64_t>(anchors[i].size());
      anchor_bar.Advance(1, names[i] + ": " + std::to_string(anchors[i].size()) + " anchors");
    }
    anchor_bar.Finish();
    LOG_INFO << "anchors: " << total << " in " << images.size() << " images (" << total / static_cast<int64_t>(images.size())
             << " per image) in " << FormatDuration(anchor_timer.ElapsedSeconds());
  }

  // Anchored keypoints look the flow up at points: no full-resolution maps.
  matcher.SetFullResolution(!anchored);
  Timer timer;
  ProgressBar bar("matching", static_cast<int64_t>(todo.size()), "pairs");
  int cached_index = -1;
  ImageView view_a;
  RefinementStats refinement_stats;
  AnchorMatchStats anchor_stats;
  std::vector<char> matched_now(pairs.size(), 0);  // pairs matched in this run, not read from the cache
  for (size_t k : todo) {
    matched_now[k] = 1;
    const auto [i, j] = pairs[k];
    if (cached_index != i) {
      view_a = {names[i], read(i)};
      cached_index = i;
    }
    const ImageView view_b{names[j], read(j)};
    std::optional<ProfileScope> section;
    section.emplace("match/dense");
    DenseMatch dense = matcher.Match(view_a, view_b);
    section.emplace("match/grey pyramids");
    const auto grey_a = prepared.Get(i, [&] { return view_a.pixels; });
    const auto grey_b = prepared.Get(j, [&] { return view_b.pixels; });
    section.emplace("match/look-up and refinement");
    if (anchored) {
      raw[k].matches = MatchAnchors(dense, anchors[i], anchors[j], *grey_a, *grey_b, o.anchors, o.refinement,
                                    &anchor_stats);
    } else {
      dense.MakeFullResolution();
      SamplingOptions sampling = o.sampling;
      sampling.seed = o.sampling.seed + static_cast<int>(k);
      raw[k].matches = SampleMatches(dense, sampling);
      if (o.refinement.enabled) {
        refinement_stats.Add(RefineCorrespondences(*grey_a, *grey_b, dense.flow_ab, o.refinement, &raw[k].matches));
      }
    }
    section.emplace("match/cache write");
    cache.Write(names[i], names[j], raw[k].matches);
    section.reset();
    ++stats.pairs_matched;
    bar.Advance(1, names[i] + " - " + names[j] + ": " + std::to_string(raw[k].matches.size()) + " matches");
  }
  bar.Finish();
  stats.seconds_matching = timer.ElapsedSeconds();
  if (sharded) {
    // The rest of the stage runs once, on the merged shards.
    cache.WriteState(kShardCompleteKey, "1");
    LOG_INFO << "shard " << o.shard_index << " of " << o.shard_count << " complete: " << shard_path;
    return stats;
  }
  for (const auto& p : raw) stats.raw_matches += static_cast<int64_t>(p.matches.size());
  if (anchored) {
    stats.refinement_input = anchor_stats.looked_up;
    stats.refinement_kept = anchor_stats.refined;
    stats.snapped = anchor_stats.snapped;
  } else {
    stats.refinement_input = refinement_stats.input;
    stats.refinement_kept = refinement_stats.refined;
  }
  if (stats.refinement_input > 0 && o.refinement.enabled) {
    LOG_INFO << "refinement kept " << stats.refinement_kept << " of " << stats.refinement_input << " ("
             << std::fixed << std::setprecision(1) << 100.0 * stats.refinement_kept / stats.refinement_input << " %)"
             << (anchored ? ", " + std::to_string(stats.snapped) + " snapped to an anchor" : std::string())
             << (anchored ? "" : ", mean shift " + std::to_string(refinement_stats.mean_shift) + " px");
  }

  // Guided pass: matches proposed through third images, verified in each
  // pair; each round chains through the matches of the rounds before.
  if (anchored && o.guided.enabled && o.refinement.enabled) {
    ProfileScope scope("match/guided matching");
    Timer guided_timer;
    GuidedStats guided;
    for (int round = 1; round <= o.guided.rounds; ++round) {
      std::vector<std::vector<Correspondence>> current(raw.size());
      for (size_t k = 0; k < raw.size(); ++k) current[k] = raw[k].matches;
      const auto proposals = ProposeThroughTracks(pairs, current);
      GuidedStats this_round;
      ProgressBar guided_bar("guided matching, round " + std::to_string(round), static_cast<int64_t>(pairs.size()),
                             "pairs");
      for (size_t k = 0; k < pairs.size(); ++k) {
        const auto [i, j] = pairs[k];
        if (!proposals[k].empty()) {
          const auto verified = VerifyProposals(proposals[k], current[k], *prepared.Get(i, [&] { return read(i); }),
                                                *prepared.Get(j, [&] { return read(j); }), o.anchors, o.refinement,
                                                o.guided, &this_round);
          raw[k].matches.insert(raw[k].matches.end(), verified.begin(), verified.end());
        }
        guided_bar.Advance(1, names[i] + " - " + names[j]);
      }
      guided_bar.Finish();
      guided.Add(this_round);
      LOG_INFO << "guided matching, round " << round << ": " << this_round.verified << " of " << this_round.proposed
               << " proposed matches verified";
      if (this_round.verified == 0) break;
    }
    stats.guided_proposed = guided.proposed;
    stats.guided_verified = guided.verified;
    LOG_INFO << "guided matching: " << guided.verified << " of " << guided.proposed
             << " matches proposed through third images verified, in "
             << FormatDuration(guided_timer.ElapsedSeconds());
  }

  // Pairs still weak: aligned and matched again (matcher/alignment.h).
  if (aligning) {
    const auto image = [&](int index) { return prepared.Get(index, [&] { return read(index); }); };
    AlignWeakPairs(pairs, names, image, read, matcher, aligner, anchors, o, cache, matched_now, &raw, &stats);
  }

  // Shared keypoints and per-pair matches, written in one transaction.
  std::optional<ProfileScope> section;
  section.emplace("match/merge into shared keypoints");
  MergedMatches merged =
      MergeCorrespondences(static_cast<int>(images.size()), raw, o.merge, anchored ? &anchors : nullptr);
  if (o.adjustment.enabled && o.refinement.enabled) {
    section.emplace("match/keypoint adjustment");
    Timer adjust_timer;
    std::vector<KeypointPairMatches> keypoint_pairs;
    for (const auto& p : merged.pairs) keypoint_pairs.push_back({p.image1, p.image2, p.matches});
    const KeypointAdjustmentStats a = AdjustKeypoints(
        keypoint_pairs, [&](int i) { return prepared.Get(i, [&] { return read(i); }); }, o.refinement, o.adjustment,
        &merged.keypoints);
    stats.keypoints_moved = a.moved;
    LOG_INFO << "keypoint adjustment: " << a.moved << " of " << a.observations << " observations in " << a.tracks
             << " tracks moved onto their track's reference (mean " << std::setprecision(3) << a.mean_move << " px) in "
             << FormatDuration(adjust_timer.ElapsedSeconds());
  }
  section.emplace("match/database write");
  const TrackStats tracks = ComputeTrackStats(merged.keypoints, merged.pairs);
  DatabaseTransaction transaction(&db);
  if (replace) {
    db.Execute("DELETE FROM keypoints;");
    db.Execute("DELETE FROM descriptors;");
    db.ClearMatches();
    db.ClearTwoViewGeometries();
  }
  for (size_t i = 0; i < images.size(); ++i) {
    db.WriteKeypoints(images[i].image_id, merged.keypoints[i]);
    stats.keypoints += static_cast<int64_t>(merged.keypoints[i].size());
  }
  for (const auto& p : merged.pairs) {
    if (p.matches.empty()) continue;
    db.WriteMatches(images[p.image1].image_id, images[p.image2].image_id, p.matches);
    stats.matches += static_cast<int64_t>(p.matches.size());
  }
  cache.WriteState("merging", fingerprint.now);
  transaction.Commit();
  cache.WriteState("merged", fingerprint.now);
  cache.WriteState("merged_settings", settings_state.now);
  if (!matcher.PrecisionName().empty()) cache.WriteState(kPrecisionKey, matcher.PrecisionName());
  section.reset();
  stats.mean_track_length = tracks.mean_length;
  stats.mean_snap_distance = merged.mean_snap_distance;
  LOG_INFO << "keypoints: " << stats.keypoints << " in " << images.size() << " images; matches: " << stats.matches
           << " in " << merged.pairs.size() << " pairs; mean track length " << tracks.mean_length
           << "; mean shift to the shared keypoint " << merged.mean_snap_distance << " px";
  return stats;
}

}  // namespace rgm
