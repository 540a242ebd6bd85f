#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>
#include <sstream>

#include "matcher/masks.h"
#include "pipeline/match_cache.h"
#include "pipeline/match_setup.h"
#include "pipeline/stages.h"
#include "util/files.h"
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
      return ReadImage((fs::path(image_path_) / names_[index]).string());
    });
  }
  static constexpr int64_t kDecodedMb = 256;
  // An image's mask (empty without --ImageReader.mask_path), kept as decoded images are.
  cv::Mat Mask(int index) {
    if (o_.mask_path.empty()) return cv::Mat();
    return *masks_.Get(index, [&] {
      ProfileScope scope("./read masks");
      const cv::Mat& image = Read(index);
      return ReadMask(o_.mask_path, names_[index], image.size());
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
  LruCache<int, cv::Mat> masks_{kDecodedMb << 20, [](const cv::Mat& m) { return static_cast<int64_t>(m.total()); }};
  std::vector<Image> images_;
  std::vector<std::string> names_;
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

void MatchRun::Settings() {
  ProfileScope scope("match/0 settings");
  // Thresholds left to the matcher (-1) take its calibrated one.
  if (o_.anchors.min_certainty < 0) o_.anchors.min_certainty = matcher_.CertaintyThreshold();
  if (o_.sampling.min_certainty < 0) o_.sampling.min_certainty = matcher_.CertaintyThreshold();
  images_ = db_.ReadAllImages();
  if (images_.empty()) RGM_USER_ERROR << db_.path() << ": the database holds no images (run rgm database_creator first)";
  o_.Check();
  for (const Image& im : images_) names_.push_back(im.name);
  anchored_ = o_.keypoints == KeypointSource::kAnchored;
  sharded_ = o_.shard_count > 1;
  merging_shards_ = !o_.merge_shard_paths.empty();
  shard_path_ = o_.shard_path.empty() ? DefaultShardPath(db_.path(), o_.shard_index, o_.shard_count) : o_.shard_path;
  // A shard keeps its pairs in its own file, in the cache's format.
  const std::string main_cache_path = o_.cache_path.empty() ? db_.path() + ".rgm-cache" : o_.cache_path;
  cache_path_ = sharded_ ? shard_path_ : main_cache_path;
  // Alignment (anchored keypoints only) changes which matches a weak pair gets.
  aligning_ = anchored_ && o_.alignment.enabled && matcher_.MatchesAnyImage();
  // The precision this workspace's matches are made in, then what else
  // changes them (never threads or paths: shards on other machines and
  // reruns elsewhere share the key). A pair's row holds its first pass:
  // alignment (after the guided rounds) keys its own rows (AlignedKey) and
  // the database's record.
  SettlePrecision(matcher_, main_cache_path);
  aligner_.SetBfloat16(PrecisionNameIsBfloat16(matcher_.PrecisionName()));
  const std::string stage_part = " | " + (anchored_ ? o_.anchors.Fingerprint() : o_.sampling.Fingerprint()) +
                                 " | " + o_.refinement.Fingerprint();
  settings_ = {matcher_.Fingerprint() + stage_part, LegacyResultPart(matcher_.Describe() + stage_part)};
  cache_ = std::make_unique<MatchCache>(cache_path_, settings_);
  images_digest_ = CheckImages(db_, images_, image_path_, *cache_, sharded_ || merging_shards_, o_.mask_path);
  if (!o_.mask_path.empty()) {
    aligner_.SetMasks([this](const std::string& name) {
      const auto it = std::find(names_.begin(), names_.end(), name);
      return it == names_.end() ? cv::Mat() : Mask(static_cast<int>(it - names_.begin()));
    });
    LOG_INFO << "masks: " << o_.mask_path << " (NAME.png per image; black pixels get no keypoint and no match)";
  }
}

void MatchRun::Pairs() {
  ProfileScope scope("match/1 pairs");
  // Retrieval: a global descriptor per image from the matcher's own features.
  cv::Mat descriptors;
  if (o_.pairing.mode == PairingMode::kRetrieval) {
    ProfileScope part("./retrieval descriptors");
    Timer retrieval_timer;
    ProgressBar retrieval_bar("retrieval features", static_cast<int64_t>(names_.size()), "images");
    std::vector<cv::Mat> local(names_.size());
    for (size_t i = 0; i < names_.size(); ++i) {
      local[i] = matcher_.LocalFeatures({names_[i], Read(static_cast<int>(i))});
      retrieval_bar.Advance(1, names_[i]);
    }
    retrieval_bar.Finish();
    descriptors = GlobalDescriptors(local, o_.pairing.retrieval);
    LOG_INFO << "retrieval: global descriptors of " << names_.size() << " images in "
             << FormatDuration(retrieval_timer.ElapsedSeconds());
  }
  pairs_ = MakePairs(names_, o_.pairing, descriptors.empty() ? nullptr : &descriptors);
  if (o_.pairing.mode == PairingMode::kRetrieval) {
    // The list in COLMAP's match-list format, for inspection or reuse (--match_type pairs).
    const std::string list_path = db_.path() + ".retrieval-pairs.txt";
    std::ostringstream list;
    for (const auto& [i, j] : pairs_) list << names_[i] << " " << names_[j] << "\n";
    WriteFileAtomically(list_path, list.str());
    LOG_INFO << "retrieval: pairs written to " << list_path;
    LOG_INFO << "retrieval: " << pairs_.size() << " pairs (" << o_.pairing.retrieval.num_neighbors
             << " most similar images each, " << o_.pairing.retrieval.sequential_neighbors << " sequential) of "
             << names_.size() * (names_.size() - 1) / 2 << " exhaustive";
  }
  stats_.pairs_total = static_cast<int>(pairs_.size());
}

bool MatchRun::Resume() {
  ProfileScope scope("match/2 resume");
  // What the keypoints in the database were made with: the settings, then
  // the images and pairs. Same settings with images added or changed: the
  // new pairs are matched and the keypoints and matches made again.
  std::ostringstream fp;
  if (aligning_) fp << " | " << aligner_.Fingerprint();
  fp << " | " << o_.guided.Fingerprint() << " | " << o_.adjustment.Fingerprint() << " | " << o_.merge.Fingerprint();
  settings_state_ = settings_.Then(fp.str());
  uint64_t pair_digest = kFnvOffset;
  for (const auto& [i, j] : pairs_) pair_digest = Fnv1aField(Fnv1aField(pair_digest, names_[i]), names_[j]);
  pair_list_ = std::to_string(pairs_.size()) + "/" + Hex16(pair_digest);
  std::ostringstream pairs_part;
  pairs_part << " | pairs=" << pairs_.size() << "/" << std::hex << pair_digest << std::dec << " images=" << images_digest_;
  fingerprint_ = settings_state_.Then(pairs_part.str());
  if (sharded_) {
    cache_->WriteState(kShardKey, std::to_string(o_.shard_index) + "/" + std::to_string(o_.shard_count));
    cache_->WriteState(kShardSettingsKey, settings_.now);
    cache_->WriteState(kShardPairsKey, pair_list_);
  }
  // The shards checked and read in before the database is looked at.
  if (merging_shards_) MergeShards(o_.merge_shard_paths, settings_, pair_list_, pairs_, names_, *cache_);

  int64_t images_with_keypoints = 0;
  for (const Image& im : images_) images_with_keypoints += db_.ExistsKeypoints(im.image_id) ? 1 : 0;
  replace_ = o_.overwrite_keypoints;
  if (images_with_keypoints > 0 && !o_.overwrite_keypoints && !sharded_) {
    if (fingerprint_.Matches(cache_->ReadState("merged"))) {
      LOG_INFO << "matching already complete for these settings (" << db_.NumMatchedPairs()
               << " matched pairs in the database); nothing to do";
      stats_.pairs_cached = stats_.pairs_total;
      return false;
    }
    // "merging" is written just before the database commit: a run killed
    // around the commit left the database either way, and is merged again.
    if (settings_state_.Matches(cache_->ReadState("merged_settings")) ||
        settings_state_.Begins(cache_->ReadState("merging"))) {
      LOG_INFO << "images or pairs differ from the last run with these settings: the new pairs are matched, then the "
                  "keypoints and matches of every image written again (two-view geometries are recomputed)";
      replace_ = true;
    } else if (cache_->ReadState("merged").empty()) {
      RGM_USER_ERROR << db_.path() << ": " << images_with_keypoints
                     << " images have keypoints that rgm did not write (colmap feature_extractor?) or whose match "
                        "cache " << cache_path_ << " is gone; pass --overwrite_keypoints 1 to replace them and their "
                        "matches";
    } else {
      RGM_USER_ERROR << db_.path() << ": the keypoints of " << images_with_keypoints
                     << " images were written by an earlier rgm run with other matching settings; pass "
                        "--overwrite_keypoints 1 to replace them and their matches (or use another database)";
    }
  }

  // Every pair of this run's share, from the cache or to be matched.
  raw_.resize(pairs_.size());
  matched_now_.assign(pairs_.size(), 0);
  for (size_t k = 0; k < pairs_.size(); ++k) {
    raw_[k].image1 = pairs_[k].first;
    raw_[k].image2 = pairs_[k].second;
    if (sharded_ && static_cast<int>(k % o_.shard_count) != o_.shard_index) continue;  // another shard's
    if (auto cached = cache_->Read(names_[pairs_[k].first], names_[pairs_[k].second])) {
      raw_[k].matches = std::move(*cached);
      ++stats_.pairs_cached;
    } else {
      todo_.push_back(k);
    }
  }
  const size_t share = sharded_ ? todo_.size() + stats_.pairs_cached : pairs_.size();
  if (sharded_) {
    LOG_INFO << "shard " << o_.shard_index << " of " << o_.shard_count << ": " << share << " of " << pairs_.size()
             << " pairs, into " << shard_path_;
    stats_.pairs_total = static_cast<int>(share);
  }
  if (stats_.pairs_cached > 0) {
    LOG_INFO << "resuming: " << stats_.pairs_cached << " of " << share << " pairs already matched";
  }
  LOG_INFO << "matcher: " << matcher_.Describe();
  LOG_INFO << "keypoints: " << ChoiceName(KeypointSourceChoices(), o_.keypoints)
           << "; refinement: " << o_.refinement.Fingerprint();
  return true;
}

void MatchRun::Anchors() {
  // Anchors of every image, made once (deterministic: a rerun finds the same).
  if (!anchored_) return;
  ProfileScope scope("match/3 anchors");
  Timer anchor_timer;
  ProgressBar anchor_bar("anchors", static_cast<int64_t>(images_.size()), "images");
  anchors_.resize(images_.size());
  int64_t total = 0;
  for (size_t i = 0; i < images_.size(); ++i) {
    const auto image = Prepared(static_cast<int>(i));
    anchors_[i] = DetectAnchors(*image, o_.anchors);
    if (!o_.mask_path.empty()) {
      const size_t before = anchors_[i].size();
      anchors_[i] = KeepUnmasked(anchors_[i], Mask(static_cast<int>(i)));
      stats_.masked_out += static_cast<int64_t>(before - anchors_[i].size());
    }
    total += static_cast<int64_t>(anchors_[i].size());
    anchor_bar.Advance(1, names_[i] + ": " + std::to_string(anchors_[i].size()) + " anchors");
  }
  anchor_bar.Finish();
  LOG_INFO << "anchors: " << total << " in " << images_.size() << " images ("
           << total / static_cast<int64_t>(images_.size()) << " per image) in "
           << FormatDuration(anchor_timer.ElapsedSeconds());
}

void MatchRun::DenseMatching() {
  ProfileScope scope("match/4 dense matching");
  // Anchored keypoints look the flow up at points: no full-resolution maps.
  matcher_.SetFullResolution(!anchored_);
  Timer timer;
  ProgressBar bar("matching", static_cast<int64_t>(todo_.size()), "pairs");
  int cached_index = -1;
  ImageView view_a;
  for (size_t k : todo_) {
    matched_now_[k] = 1;
    const auto [i, j] = pairs_[k];
    if (cached_index != i) {
      view_a = {names_[i], Read(i)};
      cached_index = i;
    }
    const ImageView view_b{names_[j], Read(j)};
    std::optional<ProfileScope> section;
    section.emplace("./matcher");
    DenseMatch dense = matcher_.Match(view_a, view_b);
    section.emplace("./grey pyramids");
    const auto grey_a = prepared_.Get(i, [&] { return view_a.pixels; });
    const auto grey_b = prepared_.Get(j, [&] { return view_b.pixels; });
    section.emplace("./look-up and refinement");
    std::vector<Correspondence>& matches = raw_[k].matches;
    if (anchored_) {
      matches = MatchAnchors(dense, anchors_[i], anchors_[j], *grey_a, *grey_b, o_.anchors, o_.refinement, &anchor_stats_);
    } else {
      dense.MakeFullResolution();
      SamplingOptions sampling = o_.sampling;
      sampling.seed = o_.sampling.seed + static_cast<int>(k);
      matches = SampleMatches(dense, sampling);
      if (o_.refinement.enabled) {
        refinement_stats_.Add(RefineCorrespondences(*grey_a, *grey_b, dense.flow_ab, o_.refinement, &matches));
      }
    }
    if (!o_.mask_path.empty()) stats_.masked_out += DropMaskedMatches(&matches, Mask(i), Mask(j));
    section.emplace("./cache write");
    cache_->Write(names_[i], names_[j], matches);
    section.reset();
    ++stats_.pairs_matched;
    bar.Advance(1, names_[i] + " - " + names_[j] + ": " + std::to_string(matches.size()) + " matches");
  }
  bar.Finish();
  stats_.seconds_matching = timer.ElapsedSeconds();
  if (sharded_) return;
  for (const auto& p : raw_) stats_.raw_matches += static_cast<int64_t>(p.matches.size());
  if (anchored_) {
    stats_.refinement_input = anchor_stats_.looked_up;
    stats_.refinement_kept = anchor_stats_.refined;
    stats_.snapped = anchor_stats_.snapped;
  } else {
    stats_.refinement_input = refinement_stats_.input;
    stats_.refinement_kept = refinement_stats_.refined;
  }
  if (stats_.refinement_input > 0 && o_.refinement.enabled) {
    LOG_INFO << "refinement kept " << stats_.refinement_kept << " of " << stats_.refinement_input << " ("
             << std::fixed << std::setprecision(1) << 100.0 * stats_.refinement_kept / stats_.refinement_input << " %)"
             << (anchored_ ? ", " + std::to_string(stats_.snapped) + " snapped to an anchor" : std::string())
             << (anchored_ ? "" : ", mean shift " + std::to_string(refinement_stats_.mean_shift) + " px");
  }
}

void MatchRun::FinishShard() {
  // The rest of the stage runs once, on the merged shards.
  cache_->WriteState(kShardCompleteKey, "1");
  LOG_INFO << "shard " << o_.shard_index << " of " << o_.shard_count << " complete: " << shard_path_;
}

void MatchRun::GuidedRounds() {
  // Matches proposed through third images, verified in each pair; each round
  // chains through the matches of the rounds before.
  if (!anchored_ || !o_.guided.enabled || !o_.refinement.enabled) return;
  ProfileScope scope("match/5 guided rounds");
  Timer guided_timer;
  GuidedStats guided;
  for (int round = 1; round <= o_.guided.rounds; ++round) {
    std::vector<std::vector<Correspondence>> current(raw_.size());
    for (size_t k = 0; k < raw_.size(); ++k) current[k] = raw_[k].matches;
    const auto proposals = ProposeThroughTracks(pairs_, current);
    GuidedStats this_round;
    ProgressBar guided_bar("guided matching, round " + std::to_string(round), static_cast<int64_t>(pairs_.size()),
                           "pairs");
    for (size_t k = 0; k < pairs_.size(); ++k) {
      const auto [i, j] = pairs_[k];
      if (!proposals[k].empty()) {
        const auto verified = VerifyProposals(proposals[k], current[k], *Prepared(i), *Prepared(j), o_.anchors,
                                              o_.refinement, o_.guided, &this_round);
        raw_[k].matches.insert(raw_[k].matches.end(), verified.begin(), verified.end());
      }
      guided_bar.Advance(1, names_[i] + " - " + names_[j]);
    }
    guided_bar.Finish();
    guided.Add(this_round);
    LOG_INFO << "guided matching, round " << round << ": " << this_round.verified << " of " << this_round.proposed
             << " proposed matches verified";
    if (this_round.verified == 0) break;
  }
  stats_.guided_proposed = guided.proposed;
  stats_.guided_verified = guided.verified;
  LOG_INFO << "guided matching: " << guided.verified << " of " << guided.proposed
           << " matches proposed through third images verified, in " << FormatDuration(guided_timer.ElapsedSeconds());
}

void MatchRun::Alignment() {
  // Every pair whose matches so far (first pass and guided rounds) have less
  // support than --Alignment.min_support gets hypotheses, is matched aligned
  // (matcher/alignment.h) and keeps the aligned matches where they have more
  // support. The aligned matches are cached beside the pair's row; they are
  // reused only when that row was too (a re-matched pair is aligned again).
  if (!aligning_) return;
  ProfileScope scope("match/6 alignment");
  Timer timer;
  // Weak: under --Alignment.min_support inliers of a fundamental matrix. Each
  // pair's matches are checked once here; AlignWeakPair takes the figure.
  std::vector<std::pair<size_t, int>> weak;  // pair, its support
  std::map<std::pair<int, int>, int> support_of;
  for (size_t k = 0; k < pairs_.size(); ++k) {
    const int support = GeometricSupport(raw_[k].matches, o_.alignment.support_max_error);
    support_of[pairs_[k]] = support;
    if (support < o_.alignment.min_support) weak.emplace_back(k, support);
  }
  if (weak.empty()) return;
  const auto support_between = [&](int a, int b) {
    const auto it = support_of.find({std::min(a, b), std::max(a, b)});
    return it == support_of.end() ? 0 : it->second;
  };
  ProgressBar bar("aligning weak pairs", static_cast<int64_t>(weak.size()), "pairs");
  int reused = 0;
  for (const auto& [k, support] : weak) {
    const auto [i, j] = pairs_[k];
    ++stats_.pairs_weak;
    Timer pair_timer;
    WeakPairRecord record;
    record.name1 = names_[i];
    record.name2 = names_[j];
    record.support = support;
    for (int third = 0; third < static_cast<int>(names_.size()); ++third) {
      if (third == i || third == j) continue;
      record.third_image_support =
          std::max(record.third_image_support, std::min(support_between(i, third), support_between(third, j)));
    }
    std::vector<Correspondence>& matches = raw_[k].matches;
    const std::string key = AlignedKey(names_[j], aligner_);
    std::optional<std::vector<Correspondence>> aligned;
    if (!matched_now_[k]) aligned = cache_->Read(names_[i], key);
    std::string how;
    int aligned_support = -1;
    if (aligned) {
      ++reused;
      how = "cached";
      aligned_support = GeometricSupport(*aligned, o_.alignment.support_max_error);
    } else {
      const AlignedPairResult r = AlignWeakPair(matcher_, aligner_, {names_[i], Read(i)}, {names_[j], Read(j)}, matches,
                                                anchors_[i], anchors_[j], *Prepared(i), *Prepared(j), o_.anchors,
                                                o_.refinement, support);
      aligned = r.aligned_by.empty() ? std::vector<Correspondence>() : r.matches;
      aligned_support = r.aligned_by.empty() ? 0 : r.support;  // r.support is the kept matches' own
      if (r.aligned_inliers > 0) {
        how = r.aligned_by.substr(0, r.aligned_by.find(" + ")) + " hypothesis, " + std::to_string(r.aligned_inliers) +
              (r.aligned_by == "search" ? " cells" : " inliers");
      }
      if (r.seeded > 0) {
        how += (how.empty() ? "" : "; ") + std::to_string(r.seeds) + " feature seeds (" +
               std::to_string(r.productive_seeds) + " productive), " + std::to_string(r.seeded) + " matches added (" +
               std::to_string(r.grown) + " by growth)";
      }
      cache_->Write(names_[i], key, *aligned);
    }
    record.cached = how == "cached";
    record.aligned_support = aligned->empty() ? -1 : aligned_support;
    record.improved = aligned_support > support;
    record.seconds = pair_timer.ElapsedSeconds();
    stats_.weak_pairs.push_back(record);
    if (aligned_support > support) {
      matches = std::move(*aligned);
      ++stats_.pairs_aligned;
      LOG_INFO << names_[i] << " - " << names_[j] << ": aligned (" << how << "): support " << support << " -> "
               << aligned_support << ", " << matches.size() << " matches";
    }
    bar.Advance(1, names_[i] + " - " + names_[j]);
  }
  bar.Finish();
  LOG_INFO << "alignment: " << weak.size() << " of " << pairs_.size() << " pairs weak after the first pass and the "
           << "guided rounds (support under " << o_.alignment.min_support << "), " << stats_.pairs_aligned
           << " matched better aligned or seeded" << (reused > 0 ? " (" + std::to_string(reused) + " from the cache)" : "")
           << ", in " << FormatDuration(timer.ElapsedSeconds());
}

void MatchRun::SharedKeypoints() {
  ProfileScope scope("match/7 shared keypoints");
  if (!o_.mask_path.empty()) {
    // What the guided rounds and alignment added, too.
    int64_t dropped = 0;
    for (auto& p : raw_) dropped += DropMaskedMatches(&p.matches, Mask(p.image1), Mask(p.image2));
    stats_.masked_out += dropped;
    LOG_INFO << "masks: " << stats_.masked_out << " anchors and matches on masked pixels dropped";
  }
  merged_ = MergeCorrespondences(static_cast<int>(images_.size()), raw_, o_.merge, anchored_ ? &anchors_ : nullptr);
  if (!o_.adjustment.enabled || !o_.refinement.enabled) return;
  ProfileScope part("./keypoint adjustment");
  Timer adjust_timer;
  std::vector<KeypointPairMatches> keypoint_pairs;
  for (const auto& p : merged_.pairs) keypoint_pairs.push_back({p.image1, p.image2, p.matches});
  const KeypointAdjustmentStats a = AdjustKeypoints(
      keypoint_pairs, [&](int i) { return Prepared(i); }, o_.refinement, o_.adjustment, &merged_.keypoints);
  stats_.keypoints_moved = a.moved;
  LOG_INFO << "keypoint adjustment: " << a.moved << " of " << a.observations << " observations in " << a.tracks
           << " tracks moved onto their track's reference (mean " << std::setprecision(3) << a.mean_move << " px) in "
           << FormatDuration(adjust_timer.ElapsedSeconds());
  if (o_.adjustment.max_match_error > 0) {
    Timer check_timer;
    const int64_t dropped =
        DropInconsistentMatches(&keypoint_pairs, [&](int i) { return Prepared(i); }, o_.refinement, o_.adjustment,
                                merged_.keypoints);
    for (size_t k = 0; k < keypoint_pairs.size(); ++k) merged_.pairs[k].matches = std::move(keypoint_pairs[k].matches);
    stats_.matches_rechecked_out = dropped;
    LOG_INFO << "re-check after adjustment: " << dropped << " matches whose refinement lands over "
             << o_.adjustment.max_match_error << " px from their keypoint dropped, in "
             << FormatDuration(check_timer.ElapsedSeconds());
  }
}

// Keypoint adjustment moves keypoints by a fraction of a pixel: one that
// crossed onto a masked pixel goes, with its matches (the others renumbered).
void MatchRun::DropMaskedKeypoints() {
  if (o_.mask_path.empty()) return;
  std::vector<std::vector<int64_t>> renumber(images_.size());
  int64_t dropped = 0;
  for (size_t i = 0; i < images_.size(); ++i) {
    const cv::Mat mask = Mask(static_cast<int>(i));
    Keypoints kept;
    renumber[i].assign(merged_.keypoints[i].size(), -1);
    for (size_t k = 0; k < merged_.keypoints[i].size(); ++k) {
      const auto& p = merged_.keypoints[i][k];
      if (!Unmasked(mask, p[0], p[1])) continue;
      renumber[i][k] = static_cast<int64_t>(kept.size());
      kept.push_back(p);
    }
    dropped += static_cast<int64_t>(merged_.keypoints[i].size() - kept.size());
    merged_.keypoints[i] = std::move(kept);
  }
  if (dropped == 0) return;
  for (auto& pair : merged_.pairs) {
    FeatureMatches kept;
    for (const auto& m : pair.matches) {
      const int64_t a = renumber[pair.image1][m[0]], b = renumber[pair.image2][m[1]];
      if (a >= 0 && b >= 0) kept.push_back({static_cast<uint32_t>(a), static_cast<uint32_t>(b)});
    }
    pair.matches = std::move(kept);
  }
  stats_.masked_out += dropped;
  LOG_INFO << "masks: " << dropped << " keypoints moved onto masked pixels by the adjustment dropped, with their matches";
}

void MatchRun::Write() {
  ProfileScope scope("match/8 database write");
  DropMaskedKeypoints();
  const TrackStats tracks = ComputeTrackStats(merged_.keypoints, merged_.pairs);
  DatabaseTransaction transaction(&db_);
  if (replace_) {
    db_.Execute("DELETE FROM keypoints;");
    db_.Execute("DELETE FROM descriptors;");
    db_.ClearMatches();
    db_.ClearTwoViewGeometries();
  }
  for (size_t i = 0; i < images_.size(); ++i) {
    db_.WriteKeypoints(images_[i].image_id, merged_.keypoints[i]);
    stats_.keypoints += static_cast<int64_t>(merged_.keypoints[i].size());
  }
  for (const auto& p : merged_.pairs) {
    if (p.matches.empty()) continue;
    db_.WriteMatches(images_[p.image1].image_id, images_[p.image2].image_id, p.matches);
    stats_.matches += static_cast<int64_t>(p.matches.size());
  }
  cache_->WriteState("merging", fingerprint_.now);
  transaction.Commit();
  cache_->WriteState("merged", fingerprint_.now);
  cache_->WriteState("merged_settings", settings_state_.now);
  if (!matcher_.PrecisionName().empty()) cache_->WriteState(kPrecisionKey, matcher_.PrecisionName());
  stats_.mean_track_length = tracks.mean_length;
  stats_.mean_snap_distance = merged_.mean_snap_distance;
  LOG_INFO << "keypoints: " << stats_.keypoints << " in " << images_.size() << " images; matches: " << stats_.matches
           << " in " << merged_.pairs.size() << " pairs; mean track length " << tracks.mean_length
           << "; mean shift to the shared keypoint " << merged_.mean_snap_distance << " px";
}
}  // namespace

MatchStats RunMatchStage(Database& db, const std::string& image_path, DenseMatcherInterface& matcher,
                         const MatchStageOptions& options) {
  MatchRun run(db, image_path, matcher, options);
  run.Settings();                          // 0
  run.Pairs();                             // 1
  if (!run.Resume()) return run.stats();   // 2: nothing left to do
  run.Anchors();                           // 3
  run.DenseMatching();                     // 4
  if (run.IsShard()) {
    run.FinishShard();
    return run.stats();
  }
  run.GuidedRounds();                      // 5
  run.Alignment();                         // 6
  run.SharedKeypoints();                   // 7
  run.Write();                             // 8
  return run.stats();
}

}  // namespace rgm
