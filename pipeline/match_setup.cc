#include "pipeline/match_setup.h"

#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>

#include "matcher/masks.h"
#include "pipeline/stages.h"
#include "util/files.h"
#include "util/hash.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/profile.h"
#include "util/progress.h"

namespace fs = std::filesystem;

namespace rgm {

// Every image of the database checked before any matching: readable, of the
// size its camera says, and its content as the cache last saw it. A changed
// image's cached pairs are forgotten (MatchCache); when its size changed, its
// own camera is made again for the new size (a camera shared with other
// images is an error). Returns a digest of all fingerprints, in order.
std::string CheckImages(Database& db, const std::vector<Image>& images, const std::string& image_path,
                        MatchCache& cache, bool read_only, const std::string& mask_path) {
  ProfileScope scope("./check images");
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
    std::string fingerprint = FileFingerprint(path);
    if (!mask_path.empty()) fingerprint += " mask " + FileFingerprint(RequireMask(mask_path, im.name));
    digest = Fnv1aField(Fnv1aField(digest, im.name), fingerprint);
    const auto seen = cache.ReadImageRecord(im.name);
    if (seen && seen->fingerprint == fingerprint) {
      bar.Advance();
      continue;
    }
    // New to the cache, or changed: decoded in full (a damaged file fails here, before any matching).
    const cv::Size size = ReadImageSize(path);
    RequireMatchableSize(path, size);
    if (!mask_path.empty()) ReadMask(mask_path, im.name, size);  // exists, readable, of the image's size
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

std::string AlignedKey(const std::string& name2, const PairAligner& aligner) {
  return name2 + "\t(aligned " + Hex16(Fnv1aField(kFnvOffset, aligner.Fingerprint())) + ")";
}

}  // namespace rgm
