// The match stage's options: their check, the keypoint sources, the matcher's
// options as the stage uses them, the shard files' default names.
#include <filesystem>
#include <string>

#include "pipeline/stages.h"
#include "util/options.h"

namespace rgm {

DenseMatcherOptions MatcherOptionsFor(const MatchStageOptions& stage, DenseMatcherOptions matcher) {
  matcher.refined_at_full_resolution = stage.keypoints == KeypointSource::kAnchored && stage.refinement.enabled;
  return matcher;
}

std::string DefaultShardPath(const std::string& database_path, int shard_index, int shard_count) {
  return database_path + ".shard-" + std::to_string(shard_index) + "-of-" + std::to_string(shard_count);
}

const ChoiceTable<KeypointSource>& KeypointSourceChoices() {
  static const ChoiceTable<KeypointSource> table = {{"anchored", KeypointSource::kAnchored},
                                                    {"sampled", KeypointSource::kSampled}};
  return table;
}

void MatchStageOptions::Check() const {
  pairing.Check();
  sampling.Check();
  anchors.Check();
  refinement.Check();
  alignment.Check();
  guided.Check();
  adjustment.Check();
  merge.Check();
  CheckOption(shard_count >= 1, "Shard.count", shard_count, "must be at least 1");
  CheckOption(shard_index >= 0 && shard_index < shard_count, "Shard.index", shard_index,
              "must be in [0, --Shard.count)");
  std::error_code ec;
  CheckOption(mask_path.empty() || std::filesystem::is_directory(mask_path, ec), "ImageReader.mask_path", mask_path,
              "must be a folder of masks (NAME.png for image NAME)");
}

}  // namespace rgm
