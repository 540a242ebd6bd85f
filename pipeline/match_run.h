// The match stage's run (pipeline/match_stage.cc, steps 0-4 and the shard's
// end; pipeline/match_tracks.cc, steps 5-8): what its steps share. Internal
// to the stage; callers use RunMatchStage (pipeline/stages.h).
#pragma once

#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "matcher/masks.h"
#include "pipeline/match_cache.h"
#include "pipeline/match_setup.h"
#include "pipeline/stages.h"
#include "util/image_io.h"
#include "util/lru_cache.h"
#include "util/profile.h"

namespace rgm {

// One run of the match stage. RunMatchStage calls its steps in order; each
// is timed in the profile as "match/N <step>" and logs what it did.
class MatchRun {
 public:
  MatchRun(Database& db, const std::string& image_path, DenseMatcherInterface& matcher, const MatchStageOptions& given)
      : db_(db), image_path_(image_path), matcher_(matcher), o_(given), aligner_(given.alignment),
        prepared_(given.refinement.levels, static_cast<int64_t>(given.refinement.image_cache_mb) << 20) {}

  void Settings();        // 0: options resolved, precision, the settings key, images checked
  void Pairs();           // 1: the pair list (retrieval: descriptors first)
  bool Resume();          // 2: shards merged, the database's record checked, cached pairs read; false: all done
  void Anchors();         // 3: anchored keypoints per image
  void DenseMatching();   // 4: the network and look-ups on every pair not cached
  bool IsShard() const { return sharded_; }
  void FinishShard();     // a shard stops after step 4
  void GuidedRounds();    // 5: matches proposed through third images, verified
  void Alignment();       // 6: weak pairs aligned and matched again
  void SharedKeypoints(); // 7: merged into keypoints per image, adjusted along tracks
  void Write();           // 8: keypoints and matches in one transaction
  void DropMaskedKeypoints();  // before the write: keypoints adjusted onto masked pixels
  const MatchStats& stats() const { return stats_; }

 private:
  // An image as decoded, kept (kDecodedMb, least recently used dropped) for
  // its next pairs: every pair of an exhaustive run reads its second image.
  // Callers only read the pixels.
  cv::Mat Read(int index) {
    return *decoded_.Get(index, [&] {
      ProfileScope scope("./read images");
      return ReadImage(ImagePath(index));
    });
  }
  std::string ImagePath(int index) const { return (std::filesystem::path(image_path_) / names_[index]).string(); }
  // Read, Prepared and Mask for the threads of a step that works on several
  // images at once (the anchors, the alignment's features): the caches under
  // caches_mutex_, the decoding and preparing outside it.
  cv::Mat ReadFromAnyThread(int index) {
    {
      std::lock_guard<std::mutex> lock(caches_mutex_);
      if (auto hit = decoded_.Find(index)) return *hit;
    }
    cv::Mat pixels = ReadImage(ImagePath(index));
    std::lock_guard<std::mutex> lock(caches_mutex_);
    decoded_.Put(index, pixels);
    return pixels;
  }
  std::shared_ptr<const RefinementImage> PreparedFromAnyThread(int index) {
    {
      std::lock_guard<std::mutex> lock(caches_mutex_);
      if (auto hit = prepared_.Find(index)) return hit;
    }
    RefinementImage made = prepared_.Make(ReadFromAnyThread(index));
    std::lock_guard<std::mutex> lock(caches_mutex_);
    return prepared_.Keep(index, std::move(made));
  }
  cv::Mat MaskFromAnyThread(int index) {
    std::lock_guard<std::mutex> lock(caches_mutex_);
    return Mask(index);
  }
  static constexpr int64_t kDecodedMb = 256;
  // An image's mask (empty without --ImageReader.mask_path), kept as decoded images are.
  cv::Mat Mask(int index) {
    if (o_.mask_path.empty()) return cv::Mat();
    return *masks_.Get(index, [&] {
      ProfileScope scope("./read masks");
      return ReadMask(o_.mask_path, names_[index], sizes_[index]);
    });
  }
  std::shared_ptr<const RefinementImage> Prepared(int index) {
    return prepared_.Get(index, [&] { return Read(index); });
  }

  Database& db_;
  const std::string image_path_;
  DenseMatcherInterface& matcher_;
  MatchStageOptions o_;
  PairAligner aligner_;
  RefinementImageCache prepared_;
  LruCache<int, cv::Mat> decoded_{kDecodedMb << 20, [](const cv::Mat& m) { return static_cast<int64_t>(m.total() * m.elemSize()); }};
  std::mutex caches_mutex_;  // decoded_, masks_, prepared_ (and a step's progress bar) while threads share them
  LruCache<int, cv::Mat> masks_{kDecodedMb << 20, [](const cv::Mat& m) { return static_cast<int64_t>(m.total()); }};
  std::vector<Image> images_;
  std::vector<std::string> names_;
  std::vector<cv::Size> sizes_;  // each image's, as its camera says (CheckImages holds them to the files)
  bool anchored_ = true, sharded_ = false, merging_shards_ = false, aligning_ = false, replace_ = false;
  std::string shard_path_, cache_path_, images_digest_, pair_list_;
  SettingsKey settings_, fingerprint_, settings_state_;
  std::unique_ptr<MatchCache> cache_;
  std::vector<std::pair<int, int>> pairs_;
  std::vector<PairCorrespondences> raw_;
  std::vector<size_t> todo_;
  std::vector<char> matched_now_;  // pairs matched in this run, not read from the cache
  std::vector<Keypoints> anchors_;
  RefinementStats refinement_stats_;
  AnchorMatchStats anchor_stats_;
  MergedMatches merged_;
  MatchStats stats_;
};

}  // namespace rgm
