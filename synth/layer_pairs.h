// Training pairs of independently moving layers, the FlyingChairs recipe on
// our photographs: a background crop under a mild homography and 2-7
// foreground objects (random star-shaped or elliptic cut-outs of other
// photos), each under its own similarity motion, stacked front to back.
//
// Every layer L is a texture placed in each frame by a 3x3 map T_L^f
// (texture -> frame f), so a reference pixel p on the front-most layer L
// moves to q = T_L^1 (T_L^0)^-1 p: exact flow, also at object borders.
// The flow is known (valid) at every pixel, occluded or out of frame, as in
// FlyingChairs, for the dense loss; the mask P (`visible`) is 1 where q is
// inside the target and L is still the front-most layer there, for the
// uncertainty head.
#pragma once

#include <random>

#include "synth/flow_sample.h"
#include "synth/photo_bank.h"

namespace rgm {

struct LayerPairOptions {
  int height = 256;                    // output size
  int width = 320;
  int min_objects = 2;                 // foreground objects per pair
  int max_objects = 7;
  double min_object_size = 0.12;       // object diameter / min(height, width)
  double max_object_size = 0.55;
  double object_translation = 0.12;    // object motion / frame size, uniform in +-
  double object_rotation_deg = 20.0;
  double object_scale = 1.25;          // scale change, log-uniform in [1/s, s]
  double background_translation = 0.06;
  double background_rotation_deg = 4.0;
  double background_scale = 1.08;
  double background_perspective = 0.03;  // corner displacement / size
};

using LayerPairGenerator = PhotoPairGenerator<LayerPairOptions>;
template <>
FlowSample LayerPairGenerator::Sample(std::mt19937& rng) const;

}  // namespace rgm
