// Driving the colmap binary (3.8, headless command-line commands) as a
// subprocess, its output appended to a log file.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

namespace rgm {

// How rgm runs colmap after matching: the binary, its log, and the user's
// colmap options passed through to the commands.
struct ColmapOptions {
  std::string binary = "colmap";  // a name on PATH or a path
  std::string log_path;           // where colmap's output goes (required to run)
  std::map<std::string, std::string> mapper_options;  // --Mapper.*: mapper (point_triangulator on the global path)
  std::map<std::string, std::string> ba_options;      // --BundleAdjustment.*: bundle_adjuster

  // The binary found, and every passed-through name one that `colmap
  // MAPPER_COMMAND -h` (resp. `colmap bundle_adjuster -h`) lists: a
  // mistyped --Mapper.* fails before any matching (UserError naming it).
  void Check(const std::string& mapper_command) const;
};

// Resolves the binary; throws UserError when it is missing.
std::string FindColmapBinary(const std::string& binary);

// Runs `colmap command args...`; throws UserError naming the command, the
// exit status and the log file when it fails.
void RunColmap(const ColmapOptions& options, const std::string& command, const std::vector<std::string>& args);

// The option names `colmap command -h` lists, without the leading "--"
// (e.g. "Mapper.min_model_size"); throws UserError when colmap cannot say.
std::set<std::string> ColmapOptionNames(const ColmapOptions& options, const std::string& command);

// The colmap version a binary reports on the first line of `colmap help`
// (e.g. "3.8", "4.2.1"); "" when it says none. Asked once per binary.
std::string ColmapVersion(const ColmapOptions& options);

// rgm's own defaults for `colmap command` made fit for the binary at hand:
// each name the binary lists is kept, one it lists under its newer name
// (COLMAP 4 renamed the mapper's image ratios to frame ratios, and more) is
// passed under that name, and one it does not know at all is left out; each
// change logged once. `given` (the user's options, checked elsewhere) wins
// over any default and is not touched.
std::map<std::string, std::string> DefaultsForBinary(const ColmapOptions& options, const std::string& command,
                                                     const std::map<std::string, std::string>& defaults,
                                                     const std::map<std::string, std::string>& given);

// "--Mapper.x value" pairs as arguments.
std::vector<std::string> OptionArgs(const std::map<std::string, std::string>& options);

// colmap bundle_adjuster on the model at `model_path`, in place, with the
// user's --BundleAdjustment.* options.
void RunBundleAdjuster(const ColmapOptions& options, const std::string& model_path);

}  // namespace rgm
