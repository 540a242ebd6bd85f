// Making the matcher a command asks for: its options checked (naming the
// flag), the shipped model found when no weights are given.
#pragma once

#include <memory>
#include <string>

#include "matcher/dense_matcher.h"

namespace rgm {

// The shipped model: next to the binary (../models, ../../models,
// ../share/rgm) or in the source tree. Empty when not found.
std::string DefaultWeightsPath();

// The RGM matcher from the options, with the shipped model when no weights
// are given (UserError when there is none).
std::unique_ptr<RGMDenseMatcher> MakeMatcher(DenseMatcherOptions options);

}  // namespace rgm
