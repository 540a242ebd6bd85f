// One correspondence between two images, in COLMAP's pixel convention (the
// first pixel's centre at (0.5, 0.5)), with a score in (0, 1].
#pragma once

namespace rgm {

struct Correspondence {
  float x1, y1, x2, y2;
  float score;
};

// The network and the renderer index pixels with centres at integers; COLMAP
// puts them at +0.5. These two are the only conversions between the two.
inline float ToColmapPixel(float network_coordinate) { return network_coordinate + 0.5f; }
inline float FromColmapPixel(float colmap_coordinate) { return colmap_coordinate - 0.5f; }

}  // namespace rgm
