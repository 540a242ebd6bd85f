#include "matcher/factory.h"

#include <unistd.h>

#include <filesystem>
#include <vector>

#include "util/logging.h"
#include "util/options.h"

namespace fs = std::filesystem;

namespace rgm {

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
  o.Check();
  if (o.weights_path.empty()) o.weights_path = DefaultWeightsPath();
  if (o.weights_path.empty()) {
    RGM_USER_ERROR << "no trained model found (models/rgm_small.rgmw next to the program); pass --Matcher.weights_path";
  }
  return std::make_unique<RGMDenseMatcher>(o);
}

}  // namespace rgm
