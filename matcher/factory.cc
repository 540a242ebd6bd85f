#include "matcher/factory.h"

#include "util/logging.h"
#include "util/options.h"

namespace rgm {

std::unique_ptr<RGMDenseMatcher> MakeMatcher(DenseMatcherOptions o) {
  o.Check();
  if (o.weights_path.empty()) o.weights_path = DefaultWeightsPath();
  if (o.weights_path.empty()) {
    RGM_USER_ERROR << "no trained model found (models/rgm_small.rgmw next to the program); pass --Matcher.weights_path";
  }
  return std::make_unique<RGMDenseMatcher>(o);
}

}  // namespace rgm
