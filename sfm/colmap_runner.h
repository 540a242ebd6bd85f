// Driving the colmap binary (3.8 to 4.2, headless command-line commands) as
// a subprocess, its output appended to a log file; option names passed as
// the version at hand names them.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "db/schema.h"

namespace rgm {

// How rgm runs colmap after matching: the binary, its log, and the user's
// colmap options passed through to the commands.
struct ColmapOptions {
  std::string binary = "colmap";  // a name on PATH or a path
  std::string log_path;           // where colmap's output goes (required to run)
  std::map<std::string, std::string> mapper_options;  // --Mapper.*: mapper (point_triangulator on the global path)
  std::map<std::string, std::string> ba_options;      // --BundleAdjustment.*: bundle_adjuster
  std::map<std::string, std::string> global_mapper_options;  // --GlobalMapper.*: COLMAP 4's global_mapper

  // The binary found, and every passed-through name one that `colmap
  // MAPPER_COMMAND -h` (resp. `colmap bundle_adjuster -h`) lists, under it
  // or its other version's name (3.x or 4.x, passed as the binary names it):
  // a mistyped --Mapper.* fails before any matching (UserError naming it).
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

// Whether the binary has `colmap command` (COLMAP 4's global_mapper, say).
bool ColmapHasCommand(const ColmapOptions& options, const std::string& command);

// The colmap version a binary reports on the first line of `colmap help`
// (e.g. "3.8", "4.2.1"); "" when it says none. Asked once per binary.
std::string ColmapVersion(const ColmapOptions& options);

// Starts asking the binary, in the background, what ColmapVersion and
// ColmapOptionNames(command) will want (`colmap help`, `colmap command -h`,
// about 0.1 s each), so that they find the answer when the run gets there.
// Nothing when the binary is missing: the caller's own checks say so.
void PrefetchColmapHelp(const ColmapOptions& options, const std::vector<std::string>& commands);

// The name an option has in COLMAP's other major version ("Mapper.ba_global_images_ratio" <->
// "Mapper.ba_global_frames_ratio"); "" when it was not renamed.
std::string OtherVersionName(const std::string& name);

// `args` for `colmap command` made fit for the binary at hand (RunColmap
// calls it): each --Section.name it lists is kept, one it lists under its
// other version's name (COLMAP 4 renamed the mapper's image ratios to frame
// ratios, the bundle adjuster's solver settings to BundleAdjustmentCeres.*,
// and more) is passed under that name, and one it knows under neither name
// is left out (rgm's own defaults; the user's were checked by Check()); each
// change logged once.
std::vector<std::string> ArgsForBinary(const ColmapOptions& options, const std::string& command,
                                       const std::vector<std::string>& args);

// The schema a new database gets: the one `name` names (--database_schema;
// "" for none), else the one of the colmap binary rgm will drive (3.8 when
// no colmap is found or it reports no version, with a log line).
SchemaVersion SchemaForNewDatabase(const ColmapOptions& options, const std::string& name);

// "--Mapper.x value" pairs as arguments.
std::vector<std::string> OptionArgs(const std::map<std::string, std::string>& options);

// colmap bundle_adjuster on the model at `model_path`, in place, with the
// user's --BundleAdjustment.* options.
void RunBundleAdjuster(const ColmapOptions& options, const std::string& model_path);

}  // namespace rgm
