// The rendered scene and camera path of the pipeline tests.
#pragma once

#include <cstdint>
#include <vector>

#include "synth/renderer.h"
#include "synth/scene.h"

namespace rgm {

// A scene for pipeline tests: a floor, walls and boxes around the origin,
// procedural textures from the seed.
Scene TestScene(uint32_t seed);

// N cameras on an arc around the origin looking at it, as a photographer
// walking around an object would take them.
std::vector<PinholeCamera> ArcCameras(int count, int width, int height, double radius, double arc_degrees,
                                      double height_above);

}  // namespace rgm
