// A texture known everywhere (its shifted or warped copies exact, not
// interpolated) and grid points on it: the images of the refinement,
// anchors, keypoint adjustment and guided matching tests.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

namespace rgm::testing {

// A texture known everywhere: a sum of many random sinusoids (periods 5-30
// px, so no window repeats nearby), and a shifted or warped copy is exact,
// not interpolated.
struct Texture {
  explicit Texture(uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> angle(0, 2 * M_PI), period(5, 30), amplitude(3, 7);
    for (int k = 0; k < 96; ++k) {
      const double t = angle(rng), w = 2 * M_PI / period(rng);
      waves.push_back({w * std::cos(t), w * std::sin(t), angle(rng), amplitude(rng)});
    }
  }
  double operator()(double x, double y) const {
    double v = 128;
    for (const auto& w : waves) v += w[3] * std::sin(w[0] * x + w[1] * y + w[2]);
    return v;
  }
  // 8-bit image whose pixel (i, j) holds the texture at warp(j, i).
  template <typename Warp>
  cv::Mat Render(int width, int height, Warp warp) const {
    cv::Mat out(height, width, CV_8UC1);
    for (int i = 0; i < height; ++i) {
      for (int j = 0; j < width; ++j) {
        const cv::Point2d s = warp(cv::Point2d(j, i));
        out.at<uint8_t>(i, j) = cv::saturate_cast<uint8_t>((*this)(s.x, s.y));
      }
    }
    return out;
  }
  std::vector<std::array<double, 4>> waves;
};

// Points on a grid inside the image, away from its border.
inline std::vector<cv::Point2f> GridPoints(int width, int height, int margin, int step) {
  std::vector<cv::Point2f> p;
  for (int y = margin; y < height - margin; y += step) {
    for (int x = margin; x < width - margin; x += step) p.emplace_back(x + 0.3f, y + 0.6f);
  }
  return p;
}

}  // namespace rgm::testing
