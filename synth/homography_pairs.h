// Training pairs cut from photographs: the target is the reference seen
// through a random homography, the reference through a smooth random local
// deformation. Both are rendered from the photo, so the flow is exact:
// with A(p) = H_a (p + D(p)) and B(q) = H_a H(q), flow(p) = H^-1 (p + D(p)) - p.
#pragma once

#include <random>

#include "synth/flow_sample.h"
#include "synth/photo_bank.h"

namespace rgm {

struct HomographyPairOptions {
  int height = 256;                  // output size
  int width = 320;
  double max_rotation_deg = 30.0;    // in-plane rotation, uniform in +-
  double large_rotation_prob = 0.1;  // then up to +-90 degrees
  double min_scale = 0.6;            // scale change, log-uniform
  double max_scale = 1.6;
  double max_perspective = 0.22;     // corner displacement / size
  double max_translation = 0.2;      // / size
  double max_deformation = 0.02;     // smooth local deformation amplitude / size
  double mild_prob = 0.35;           // pairs with every range above shrunk 4x (small motion)
};

using HomographyPairGenerator = PhotoPairGenerator<HomographyPairOptions>;
template <>
FlowSample HomographyPairGenerator::Sample(std::mt19937& rng) const;

}  // namespace rgm
