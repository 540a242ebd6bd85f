// Which image pairs to match: exhaustive, sequential (with COLMAP's
// quadratic overlap), a COLMAP match-list file, or retrieval by global
// descriptors (sfm/retrieval.h).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "sfm/retrieval.h"

namespace rgm {

struct PairingOptions {
  std::string mode = "exhaustive";  // exhaustive | sequential | file | retrieval
  int overlap = 10;                 // sequential: neighbours after each image
  bool quadratic_overlap = true;    // sequential: also neighbours at 2^k
  std::string pairs_path;           // file: "name1 name2" per line
  RetrievalOptions retrieval;       // retrieval
};

// Pairs of indices into `names` (sorted by name for sequential mode, as
// COLMAP orders by name), each pair (i, j) with i != j, no duplicates
// (either order). Throws UserError for bad options or unknown names.
// Retrieval needs the images' global descriptors (GlobalDescriptors, one
// row per name).
std::vector<std::pair<int, int>> MakePairs(const std::vector<std::string>& names, const PairingOptions& options,
                                           const cv::Mat* descriptors = nullptr);

}  // namespace rgm
