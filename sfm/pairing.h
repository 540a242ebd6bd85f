// Which image pairs to match: exhaustive, sequential (with COLMAP's
// quadratic overlap), a COLMAP match-list file, or retrieval by global
// descriptors (sfm/retrieval.h).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "sfm/retrieval.h"
#include "util/options.h"

namespace rgm {

// --match_type: which pairs are matched.
enum class PairingMode {
  kExhaustive,  // every pair
  kSequential,  // each image with the next --SequentialMatching.overlap (and 2^k apart)
  kPairs,       // the pairs of --match_list_path
  kRetrieval,   // each image with its most similar ones (sfm/retrieval.h)
};
const ChoiceTable<PairingMode>& PairingModeChoices();

struct PairingOptions {
  PairingMode mode = PairingMode::kExhaustive;
  int overlap = 10;                 // sequential: neighbours after each image
  bool quadratic_overlap = true;    // sequential: also neighbours at 2^k
  std::string match_list_path;      // kPairs: "name1 name2" per line
  RetrievalOptions retrieval;       // retrieval

  // The options of the chosen mode, each bad value a UserError naming its
  // flag; commands call it after parsing, MakePairs again.
  void Check() const;
};

// Pairs of indices into `names` (sorted by name for sequential mode, as
// COLMAP orders by name), each pair (i, j) with i != j, no duplicates
// (either order). Throws UserError for bad options or unknown names.
// Retrieval needs the images' global descriptors (GlobalDescriptors, one
// row per name).
std::vector<std::pair<int, int>> MakePairs(const std::vector<std::string>& names, const PairingOptions& options,
                                           const cv::Mat* descriptors = nullptr);

}  // namespace rgm
