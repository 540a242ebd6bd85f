// The match stage, steps 5-8: guided rounds, alignment, shared keypoints and
// the database write (steps 0-4: pipeline/match_stage.cc).
#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>

#include "pipeline/match_run.h"
#include "util/files.h"
#include "util/hash.h"
#include "util/logging.h"
#include "util/progress.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {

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
  // The aligned matches of earlier runs, then the features of the images
  // whose pairs are aligned now, several images at once.
  std::vector<std::optional<std::vector<Correspondence>>> cached(weak.size());
  std::vector<PairAligner::FeatureSource> sources;
  std::set<int> sourced;
  for (size_t w = 0; w < weak.size(); ++w) {
    const auto [i, j] = pairs_[weak[w].first];
    if (!matched_now_[weak[w].first]) cached[w] = cache_->Read(names_[i], AlignedKey(names_[j], aligner_));
    if (cached[w]) continue;
    for (const int index : {i, j}) {
      if (!sourced.insert(index).second) continue;
      PairAligner::FeatureSource source{names_[index], sizes_[index], nullptr, nullptr};
      source.pixels = [this, index] { return ReadFromAnyThread(index); };
      if (!o_.mask_path.empty()) source.mask = [this, index] { return MaskFromAnyThread(index); };
      sources.push_back(std::move(source));
    }
  }
  aligner_.PrepareFeatures(sources);
  ProgressBar bar("aligning weak pairs", static_cast<int64_t>(weak.size()), "pairs");
  int reused = 0;
  for (size_t w = 0; w < weak.size(); ++w) {
    const auto [k, support] = weak[w];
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
    std::optional<std::vector<Correspondence>> aligned = std::move(cached[w]);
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

}  // namespace rgm
