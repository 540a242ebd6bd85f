// A rendered street for the scaling benchmark (bench/render_collection.cc)
// and the tests: textured facades on both sides, a floor and boxes, and
// photographs taken walking down it and back on the other side of the road,
// both laps facing the same facade (the way back sees again what the way out
// saw). Facades seen from a walk along them are the views whose pairs barely
// pin a camera's focal length.
#pragma once

#include <cstdint>
#include <vector>

#include "synth/camera.h"
#include "synth/scene.h"

namespace rgm {

// The street along x from -8 to length + 8, facades at z = -6 and z = +6 (6
// high), world up -y.
Scene StreetScene(double length, uint32_t seed);

// Its n cameras, kStreetStep apart along a lap: out along +x at z = -3, eye
// 1.6 high; back along -x at z = -1, eye 2.4 high, half a step shifted. Both
// look at the facade z = +6, turned 25 degrees the way they walk; focal
// length 0.8 x the larger image side.
std::vector<PinholeCamera> StreetCameras(int n, int width, int height);

constexpr double kStreetStep = 0.5;  // street length between photographs of one lap

}  // namespace rgm
