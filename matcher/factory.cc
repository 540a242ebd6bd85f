#include "matcher/factory.h"

#include <unistd.h>

#include <filesystem>
#include <vector>

#include "util/logging.h"
#include "util/options.h"

namespace fs = std::filesystem;

namespace rgm {

void CheckMatcherOptions(const DenseMatcherOptions& o) {
  std::error_code ec;
  if (!o.weights_path.empty() && fs::is_directory(o.weights_path, ec)) {
    RGM_USER_ERROR << "--Matcher.weights_path " << o.weights_path << ": is a folder, not a weights file";
  }
  CheckOption(o.max_image_size >= 64, "Matcher.max_image_size", o.max_image_size, "must be at least 64");
  if (!o.iterations.empty()) ParseIterations(o.iterations, "Matcher.iterations");
  CheckOption(o.threads >= 0, "Matcher.threads", o.threads, "must not be negative (0: all cores)");
  CheckOption(o.max_corr_mb > 0, "Matcher.max_corr_mb", o.max_corr_mb, "must be positive");
  CheckOption(o.low_memory_mpx >= 0, "Matcher.low_memory_mpx", o.low_memory_mpx, "must not be negative");
  CheckOption(o.feature_cache_mb >= 0, "Matcher.feature_cache_mb", o.feature_cache_mb, "must not be negative");
  CheckOption(o.min_overlap >= 0 && o.min_overlap < 1, "Matcher.min_overlap", o.min_overlap, "must be in [0, 1)");
}

std::string DefaultWeightsPath() {
  const std::string file = "models/rgm_small.rgmw";
  std::vector<fs::path> roots;
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n > 0) {
    buf[n] = '\0';
    const fs::path exe_dir = fs::path(buf).parent_path();
    roots = {exe_dir, exe_dir.parent_path(), exe_dir.parent_path().parent_path(), exe_dir.parent_path() / "share/rgm"};
  }
#ifdef RGM_SOURCE_DIR
  roots.emplace_back(RGM_SOURCE_DIR);
#endif
  for (const auto& r : roots) {
    std::error_code ec;
    if (fs::exists(r / file, ec)) return (r / file).string();
  }
  return "";
}

std::unique_ptr<RGMDenseMatcher> MakeMatcher(DenseMatcherOptions o) {
  CheckMatcherOptions(o);
  if (o.weights_path.empty()) o.weights_path = DefaultWeightsPath();
  if (o.weights_path.empty()) {
    RGM_USER_ERROR << "no trained model found (models/rgm_small.rgmw next to the program); pass --Matcher.weights_path";
  }
  return std::make_unique<RGMDenseMatcher>(o);
}

}  // namespace rgm
