// What the match stage (pipeline/match_stage.cc) stands on: the images
// checked against the database and the cache, the workspace's precision
// settled, shard files checked and merged, the refinement's image cache and
// the cache keys of aligned pairs.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <functional>
#include <memory>
#include <opencv2/core.hpp>

#include "db/database.h"
#include "matcher/alignment.h"
#include "matcher/refinement.h"
#include "util/lru_cache.h"
#include "matcher/dense_matcher.h"
#include "pipeline/match_cache.h"

namespace rgm {

// What a shard file records beside its pairs, checked by the merge.
inline constexpr const char* kShardKey = "shard";           // "I/N"
inline constexpr const char* kShardSettingsKey = "shard_settings";
inline constexpr const char* kShardPairsKey = "shard_pair_list";  // count/digest of the whole pair list
inline constexpr const char* kShardCompleteKey = "shard_complete";

// The workspace's precision, in its match cache (DB.rgm-cache).
inline constexpr const char* kPrecisionKey = "precision";

// Every image of the database checked before any matching: readable, of the
// size its camera says, and its content as the cache last saw it. A changed
// image's cached pairs are forgotten (MatchCache); when its size changed, its
// own camera is made again for the new size (a camera shared with other
// images is an error). Returns a digest of all fingerprints, in order.
// With masks (mask_path non-empty) every image's mask must exist; its
// fingerprint joins the image's (a changed mask re-matches the image's
// pairs), and a new or changed one is read and its size checked.
std::string CheckImages(Database& db, const std::vector<Image>& images, const std::string& image_path,
                        MatchCache& cache, bool read_only, const std::string& mask_path = "");

// Every shard checked against this run before anything is copied; then their
// pairs read into `cache`. Returns the number of pairs copied.
int MergeShards(const std::vector<std::string>& paths, const SettingsKey& settings, const std::string& pair_list,
                const std::vector<std::pair<int, int>>& pairs, const std::vector<std::string>& names,
                MatchCache& cache);

// Step 0: --Matcher.precision auto is bfloat16 on a CPU with it and float32
// on one without; the matches differ, so a workspace keeps one: the first run
// or shard records its choice, and every later shard, merge and rerun left on
// auto adopts it, saying so. A precision the user chose is kept, with a
// warning where the workspace's matches were made in the other (those are
// matched again).
void SettlePrecision(DenseMatcherInterface& matcher, const std::string& main_cache_path);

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
  // The image prepared from `pixels` (not kept: Keep it), for callers that
  // prepare several at once.
  RefinementImage Make(const cv::Mat& pixels) const { return RefinementImage(pixels, levels_); }
  std::shared_ptr<const RefinementImage> Find(int index) { return cache_.Find(index); }
  std::shared_ptr<const RefinementImage> Keep(int index, RefinementImage image) {
    return cache_.Put(index, std::move(image));
  }

 private:
  int levels_;
  LruCache<int, RefinementImage> cache_;
};

// The match cache's key of a pair's aligned matches (beside its first-pass
// row), by the alignment settings they were made with.
std::string AlignedKey(const std::string& name2, const PairAligner& aligner);

}  // namespace rgm
