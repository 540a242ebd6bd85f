// Multiply-accumulate count of one RGM forward pass, from the options and
// the input size: the convolutions, linear layers, attention, correlations
// and the uncertainty head (elementwise work is left out). GFLOPs = 2 MACs.
#pragma once

#include <array>
#include <cstdint>

#include "network/options.h"

namespace rgm {

struct FlopCount {
  double pyramid = 0, transformers = 0, correlation = 0, refinement = 0, uncertainty = 0;
  double Total() const { return pyramid + transformers + correlation + refinement + uncertainty; }
};

// MACs for matching one pair of H x W images (H, W multiples of the size
// multiple), both directions when `bidirectional`, with the uncertainty head.
FlopCount CountMacs(const RGMOptions& options, int64_t height, int64_t width, const std::array<int, 3>& iters,
                    bool bidirectional);

int64_t CountParameters(const RGMOptions& options);

}  // namespace rgm
