// The match stage, steps 0-4 (settings, pairs, resume, anchors, dense
// matching) and RunMatchStage, which calls every step in order; steps 5-8:
// pipeline/match_tracks.cc.
#include <algorithm>
#include <filesystem>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>

#include "pipeline/match_run.h"
#include "util/files.h"
#include "util/hash.h"
#include "util/logging.h"
#include "util/progress.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {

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
  std::map<int64_t, cv::Size> camera_sizes;
  for (const Camera& c : db_.ReadAllCameras()) camera_sizes[c.camera_id] = cv::Size(c.width, c.height);
  for (const Image& im : images_) sizes_.push_back(camera_sizes.at(im.camera_id));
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
  PairingOptions pairing = o_.pairing;
  const int n = static_cast<int>(names_.size());
  pairing.mode = ResolvedPairingMode(o_.pairing, n, matcher_.HasLocalFeatures());
  const PairingMode mode = pairing.mode;
  stats_.pairing = ChoiceName(PairingModeChoices(), mode);
  if (o_.pairing.mode == PairingMode::kAuto) {
    const bool many = n - 1 > o_.pairing.retrieval.num_neighbors;
    LOG_INFO << "pairs: auto: " << n << " images, " << (many ? "more than" : "at most")
             << " --Retrieval.num_neighbors + 1 (" << o_.pairing.retrieval.num_neighbors + 1 << ")"
             << (many && mode != PairingMode::kRetrieval ? ", but the matcher has no retrieval features" : "") << ": "
             << stats_.pairing << (mode == PairingMode::kRetrieval ? " (--match_type exhaustive matches every pair)" : "");
  }
  if (mode == PairingMode::kRetrieval) {
    ProfileScope part("./retrieval descriptors");
    Timer retrieval_timer;
    ProgressBar retrieval_bar("retrieval features", static_cast<int64_t>(names_.size()), "images");
    std::vector<cv::Mat> local(names_.size());
    for (size_t i = 0; i < names_.size(); ++i) {
      local[i] = matcher_.LocalFeatures({names_[i], Read(static_cast<int>(i))});
      retrieval_bar.Advance(1, names_[i]);
    }
    retrieval_bar.Finish();
    descriptors = GlobalDescriptors(local, pairing.retrieval);
    LOG_INFO << "retrieval: global descriptors of " << names_.size() << " images in "
             << FormatDuration(retrieval_timer.ElapsedSeconds());
  }
  pairs_ = MakePairs(names_, pairing, descriptors.empty() ? nullptr : &descriptors);
  if (mode == PairingMode::kRetrieval) {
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
  // Several images at once, one thread each: an image's decoding is serial,
  // and two threads on one image's corners gave 1.3-1.5 cores.
  std::vector<std::exception_ptr> failed(images_.size());
  cv::parallel_for_(cv::Range(0, static_cast<int>(images_.size())), [&](const cv::Range& range) {
    for (int i = range.start; i < range.end; ++i) {
      try {
        anchors_[i] = DetectAnchors(*PreparedFromAnyThread(i), o_.anchors);
        std::lock_guard<std::mutex> lock(caches_mutex_);
        anchor_bar.Advance(1, names_[i] + ": " + std::to_string(anchors_[i].size()) + " anchors");
      } catch (...) {
        failed[i] = std::current_exception();
      }
    }
  }, static_cast<double>(images_.size()));
  for (const std::exception_ptr& e : failed) {
    if (e) std::rethrow_exception(e);
  }
  for (size_t i = 0; i < images_.size(); ++i) {
    if (!o_.mask_path.empty()) {
      const size_t before = anchors_[i].size();
      anchors_[i] = KeepUnmasked(anchors_[i], Mask(static_cast<int>(i)));
      stats_.masked_out += static_cast<int64_t>(before - anchors_[i].size());
    }
    total += static_cast<int64_t>(anchors_[i].size());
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
             << (anchored_ ? ", " + std::to_string(stats_.snapped) + " snapped to an anchor; " +
                                 std::to_string(anchor_stats_.out_of_reach) +
                                 " not refined (no anchor within the snap radius and largest move)"
                           : std::string())
             << (anchored_ ? "" : ", mean shift " + std::to_string(refinement_stats_.mean_shift) + " px");
  }
}

void MatchRun::FinishShard() {
  // The rest of the stage runs once, on the merged shards.
  cache_->WriteState(kShardCompleteKey, "1");
  LOG_INFO << "shard " << o_.shard_index << " of " << o_.shard_count << " complete: " << shard_path_;
}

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
