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
  kAuto,        // exhaustive while every image has at most --Retrieval.num_neighbors others, else retrieval
  kExhaustive,  // every pair
  kSequential,  // each image with the next --SequentialMatching.overlap (and 2^k apart)
  kPairs,       // the pairs of --match_list_path
  kRetrieval,   // each image with its most similar ones (sfm/retrieval.h)
};
const ChoiceTable<PairingMode>& PairingModeChoices();

struct PairingOptions {
  PairingMode mode = PairingMode::kAuto;
  int overlap = 10;                 // sequential: neighbours after each image
  bool quadratic_overlap = true;    // sequential: also neighbours at 2^k
  std::string match_list_path;      // kPairs: "name1 name2" per line
  RetrievalOptions retrieval;       // retrieval

  // The options of the chosen mode, each bad value a UserError naming its
  // flag; commands call it after parsing, MakePairs again.
  void Check() const;
};

// The mode `options` gives for a collection of `num_images`: kAuto resolves
// to kExhaustive while each image has at most retrieval.num_neighbors others
// (retrieval would pick every pair), else to kRetrieval; the others are
// themselves. Measured (BENCHMARKS.md, "Which pairs"): Herz-Jesus-P25 with 10
// neighbours matches 132 of 300 pairs, AUC@5 92.7 against 92.6, in 0.55x the
// time; rendered courtyards of one repeated facade 95.0 against 45.7 (19
// views) and, with 12 neighbours, 98.4 against 69.4 (30 views)
// (the dropped pairs were the repeated facade's false ones).
// A matcher without retrieval features (`retrieval_available` false) makes
// kAuto exhaustive.
PairingMode ResolvedPairingMode(const PairingOptions& options, int num_images, bool retrieval_available = true);

// Pairs of indices into `names` (sorted by name for sequential mode, as
// COLMAP orders by name), each pair (i, j) with i != j, no duplicates
// (either order). Throws UserError for bad options or unknown names.
// Retrieval (kAuto resolved to it) needs the images' global descriptors
// (GlobalDescriptors, one row per name).
std::vector<std::pair<int, int>> MakePairs(const std::vector<std::string>& names, const PairingOptions& options,
                                           const cv::Mat* descriptors = nullptr);

}  // namespace rgm
