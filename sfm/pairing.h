// Which image pairs to match: exhaustive, sequential (with COLMAP's
// quadratic overlap), or a COLMAP match-list file. Retrieval-based pairing
// would be another PairingOptions::mode.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace rgm {

struct PairingOptions {
  std::string mode = "exhaustive";  // exhaustive | sequential | file
  int overlap = 10;                 // sequential: neighbours after each image
  bool quadratic_overlap = true;    // sequential: also neighbours at 2^k
  std::string pairs_path;           // file: "name1 name2" per line
};

// Pairs of indices into `names` (sorted by name for sequential mode, as
// COLMAP orders by name), each pair (i, j) with i != j, no duplicates
// (either order). Throws UserError for bad options or unknown names.
std::vector<std::pair<int, int>> MakePairs(const std::vector<std::string>& names, const PairingOptions& options);

}  // namespace rgm
