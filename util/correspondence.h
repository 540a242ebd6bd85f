// One correspondence between two images, in COLMAP's pixel convention (the
// first pixel's centre at (0.5, 0.5)), with a score in (0, 1].
#pragma once

#include <cstdint>
#include <cstring>

namespace rgm {

struct Correspondence {
  float x1, y1, x2, y2;
  float score;
};

// The network and the renderer index pixels with centres at integers; COLMAP
// puts them at +0.5. These two are the only conversions between the two.
inline float ToColmapPixel(float network_coordinate) { return network_coordinate + 0.5f; }
inline float FromColmapPixel(float colmap_coordinate) { return colmap_coordinate - 0.5f; }

// A key of a point's exact coordinates (their bits): ends of matches that
// carry the same keypoint's coordinates (anchored keypoints) meet under it.
inline uint64_t ExactPointKey(float x, float y) {
  uint32_t bx, by;
  std::memcpy(&bx, &x, 4);
  std::memcpy(&by, &y, 4);
  return (static_cast<uint64_t>(by) << 32) | bx;
}

}  // namespace rgm
