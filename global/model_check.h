// Step 6's input on the global path: each verified pair between posed images
// checked against the posed model (its poses and cameras), and what
// contradicts it taken out of the database colmap triangulates from. A pair's
// own fundamental matrix bends to fit what it verified, a wrong cluster of
// matches included; the model's relative pose, from every pair at once, does
// not.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "sfm/model_io.h"

namespace rgm {

class Database;

// Inliers farther than triangulation_max_error_px from the model's epipolar
// lines (symmetric, in pixels) are left out, and so is a pair with more than
// pair_max_off_share of its inliers beyond pair_check_error_px (its own
// geometry bent to a wrong cluster), unless an image would lose its last
// pair of 30 inliers. Measured (BENCHMARKS.md, "Against COLMAP 4.2"):
// fountain every 3rd's widest pair, seeded by the alignment, had 11 of its 76
// inliers 5.8-13.5 px off the true epipolar lines in one patch, within 4 px
// of its own geometry; AUC@5 92.7 -> 93.3, the rendered courtyards'
// +0.2-0.3, the other scenes within 0.1.
struct ModelCheckOptions {
  double triangulation_max_error_px = 4.0;  // 0: no check, no copy
  double pair_check_error_px = 2.0;
  double pair_max_off_share = 0.1;
  // Each bad value a UserError naming its --PoseGraph.* flag.
  void Check() const;
};

// What the check left out of triangulation.
struct ModelCheckReport {
  int64_t pairs = 0, inliers = 0;  // pairs between posed images checked, and their inliers
  int64_t inliers_left_out = 0;    // those over the error, and those of the pairs left out
  int pairs_left_out = 0;
  std::vector<std::string> pairs_left_out_names;  // "A - B (share %)"
};

// Checks each verified pair of `database` between images `model` poses and
// rewrites its two_view_geometries without what the model contradicts.
ModelCheckReport CheckPairsAgainstModel(Database* database, const Model& model, const ModelCheckOptions& options);

// The database colmap triangulates from: with the check on, a copy of
// `database_path` at `copy_path`, checked (the report in `report`, a line
// logged) and removed when this goes; with it off, `database_path` itself.
class CheckedDatabase {
 public:
  CheckedDatabase(const std::string& database_path, const std::string& copy_path, const Model& model,
                  const ModelCheckOptions& options, ModelCheckReport* report);
  ~CheckedDatabase();
  CheckedDatabase(const CheckedDatabase&) = delete;
  CheckedDatabase& operator=(const CheckedDatabase&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::string copy_;  // removed on destruction ("": none made)
};

}  // namespace rgm
