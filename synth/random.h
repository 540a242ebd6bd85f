// Small helpers shared by the synthetic generators.
#pragma once

#include <opencv2/core.hpp>
#include <random>

namespace rgm {

inline double Uniform(std::mt19937& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

// H applied to the point (x, y), with the perspective division.
inline cv::Point2d ApplyHomography(const cv::Matx33d& H, double x, double y) {
  const double z = H(2, 0) * x + H(2, 1) * y + H(2, 2);
  return {(H(0, 0) * x + H(0, 1) * y + H(0, 2)) / z, (H(1, 0) * x + H(1, 1) * y + H(1, 2)) / z};
}

}  // namespace rgm
