// Making the matcher a command asks for: its options checked (naming the
// flag), the shipped model found when no weights are given.
#pragma once

#include <memory>
#include <string>

#include "matcher/dense_matcher.h"
#include "network/weights.h"  // DefaultWeightsPath

namespace rgm {

// The RGM matcher from the options, with the shipped model when no weights
// are given (UserError when there is none).
std::unique_ptr<RGMDenseMatcher> MakeMatcher(DenseMatcherOptions options);

}  // namespace rgm
