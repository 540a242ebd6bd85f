// Driving the colmap binary (3.8, headless command-line commands) as a
// subprocess, its output appended to a log file.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

namespace rgm {

struct ColmapOptions {
  std::string binary = "colmap";  // a name on PATH or a path
  std::string log_path;           // where colmap's output goes (required)
};

// Resolves the binary; throws UserError when it is missing.
std::string FindColmapBinary(const std::string& binary);

// Runs `colmap command args...`; throws UserError naming the command, the
// exit status and the log file when it fails.
void RunColmap(const ColmapOptions& options, const std::string& command, const std::vector<std::string>& args);

// The option names `colmap command -h` lists, without the leading "--"
// (e.g. "Mapper.min_model_size"); throws UserError when colmap cannot say.
std::set<std::string> ColmapOptionNames(const ColmapOptions& options, const std::string& command);

// "--Mapper.x value" pairs as arguments.
std::vector<std::string> OptionArgs(const std::map<std::string, std::string>& options);

// colmap bundle_adjuster on the model at `model_path`, in place, with the
// user's --BundleAdjustment.* options.
void RunBundleAdjuster(const ColmapOptions& options, const std::string& model_path,
                       const std::map<std::string, std::string>& ba_options);

}  // namespace rgm
