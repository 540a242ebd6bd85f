#include <filesystem>
#include <sstream>

#include "pipeline/match_cache.h"
#include "pipeline/stages.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/progress.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

std::string SamplingFingerprint(const SamplingOptions& s) {
  std::ostringstream out;
  out << "n=" << s.num_matches << " minc=" << s.min_certainty << " sat=" << s.certainty_saturation
      << " bal=" << s.balanced << " bw=" << s.kde_bandwidth << " exp=" << s.expansion << " iso=" << s.isolated_density
      << " lattice=" << s.lattice_step << " seed=" << s.seed;
  return out.str();
}

}  // namespace

MatchStats RunMatchStage(Database& db, const std::string& image_path, DenseMatcherInterface& matcher,
                         const MatchStageOptions& o) {
  const std::vector<Image> images = db.ReadAllImages();
  if (images.empty()) RGM_USER_ERROR << db.path() << ": the database holds no images (run rgm database_creator first)";
  std::vector<std::string> names;
  for (const Image& im : images) names.push_back(im.name);
  const auto pairs = MakePairs(names, o.pairing);
  MatchStats stats;
  stats.pairs_total = static_cast<int>(pairs.size());

  const std::string cache_path = o.cache_path.empty() ? db.path() + ".rgm-cache" : o.cache_path;
  const std::string settings = matcher.Describe() + " | " + SamplingFingerprint(o.sampling);
  MatchCache cache(cache_path, settings);
  std::ostringstream fp;
  fp << settings << " | pairs=" << pairs.size() << " cell=" << o.tracks.cell_size << " max=" << o.tracks.max_keypoints;
  const std::string fingerprint = fp.str();

  int64_t images_with_keypoints = 0;
  for (const Image& im : images) images_with_keypoints += db.ExistsKeypoints(im.image_id) ? 1 : 0;
  if (images_with_keypoints > 0 && !o.overwrite_keypoints) {
    if (cache.ReadState("merged") == fingerprint) {
      LOG_INFO << "matching already complete for these settings (" << db.NumMatchedPairs()
               << " matched pairs in the database); nothing to do";
      stats.pairs_cached = stats.pairs_total;
      return stats;
    }
    RGM_USER_ERROR << db.path() << ": " << images_with_keypoints
                   << " images already have keypoints (e.g. from colmap feature_extractor or an earlier run with other "
                      "settings); pass --overwrite_keypoints 1 to replace them and their matches";
  }

  // Dense matching of every pair not in the cache.
  std::vector<PairCorrespondences> raw(pairs.size());
  std::vector<size_t> todo;
  for (size_t k = 0; k < pairs.size(); ++k) {
    raw[k].image1 = pairs[k].first;
    raw[k].image2 = pairs[k].second;
    if (auto cached = cache.Read(names[pairs[k].first], names[pairs[k].second])) {
      raw[k].matches = std::move(*cached);
      ++stats.pairs_cached;
    } else {
      todo.push_back(k);
    }
  }
  if (stats.pairs_cached > 0) LOG_INFO << "resuming: " << stats.pairs_cached << " of " << pairs.size() << " pairs already matched";
  LOG_INFO << "matcher: " << matcher.Describe();
  Timer timer;
  ProgressBar bar("matching", static_cast<int64_t>(todo.size()), "pairs");
  int cached_index = -1;
  ImageView view_a;
  for (size_t k : todo) {
    const auto [i, j] = pairs[k];
    if (cached_index != i) {
      view_a = {names[i], ReadImage((fs::path(image_path) / names[i]).string())};
      cached_index = i;
    }
    const ImageView view_b{names[j], ReadImage((fs::path(image_path) / names[j]).string())};
    const DenseMatch dense = matcher.Match(view_a, view_b);
    SamplingOptions sampling = o.sampling;
    sampling.seed = o.sampling.seed + static_cast<int>(k);
    raw[k].matches = SampleMatches(dense, sampling);
    cache.Write(names[i], names[j], raw[k].matches);
    ++stats.pairs_matched;
    bar.Advance(1, names[i] + " - " + names[j] + ": " + std::to_string(raw[k].matches.size()) + " matches");
  }
  bar.Finish();
  stats.seconds_matching = timer.ElapsedSeconds();
  for (const auto& p : raw) stats.raw_matches += static_cast<int64_t>(p.matches.size());

  // Shared keypoints and per-pair matches, written in one transaction.
  const MergedMatches merged = MergeCorrespondences(static_cast<int>(images.size()), raw, o.tracks);
  const TrackStats tracks = ComputeTrackStats(merged.keypoints, merged.pairs);
  DatabaseTransaction transaction(&db);
  if (o.overwrite_keypoints) {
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
  transaction.Commit();
  cache.WriteState("merged", fingerprint);
  stats.mean_track_length = tracks.mean_length;
  stats.mean_snap_distance = merged.mean_snap_distance;
  LOG_INFO << "keypoints: " << stats.keypoints << " in " << images.size() << " images; matches: " << stats.matches
           << " in " << merged.pairs.size() << " pairs; mean track length " << tracks.mean_length
           << "; mean shift to the shared keypoint " << merged.mean_snap_distance << " px";
  return stats;
}

}  // namespace rgm
