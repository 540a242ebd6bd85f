// Nearest-point look-ups among 2D points (keypoints, anchors) on a grid of
// square cells of the search radius: the nearest within it lies in the 3 x 3
// cells around a position.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace rgm {

class PointGrid {
 public:
  using Points = std::vector<std::array<float, 2>>;
  // `points` must outlive the grid.
  PointGrid(const Points& points, double radius) : points_(points), cell_(std::max(radius, 1e-3)) {
    for (size_t i = 0; i < points.size(); ++i) cells_[Key(Cell(points[i][0]), Cell(points[i][1]))].push_back(static_cast<int>(i));
  }
  // Index of the nearest point within `radius` (at most the grid's) of (x, y),
  // or -1; its distance in *distance.
  int Nearest(float x, float y, double radius, double* distance) const {
    const int64_t cx = Cell(x), cy = Cell(y);
    int best = -1;
    double best_d2 = radius * radius;
    for (int64_t dy = -1; dy <= 1; ++dy) {
      for (int64_t dx = -1; dx <= 1; ++dx) {
        const auto it = cells_.find(Key(cx + dx, cy + dy));
        if (it == cells_.end()) continue;
        for (int i : it->second) {
          const double ex = points_[i][0] - x, ey = points_[i][1] - y, d2 = ex * ex + ey * ey;
          if (d2 <= best_d2) {
            best_d2 = d2;
            best = i;
          }
        }
      }
    }
    *distance = std::sqrt(best_d2);
    return best;
  }

 private:
  int64_t Cell(float v) const { return static_cast<int64_t>(std::floor(v / cell_)); }
  static int64_t Key(int64_t cx, int64_t cy) { return (cy << 32) ^ (cx & 0xffffffff); }
  const Points& points_;
  double cell_;
  std::unordered_map<int64_t, std::vector<int>> cells_;
};

}  // namespace rgm
