// Geometry on images shared by the correspondence pipeline (refinement,
// anchors, guided matching, keypoint adjustment, alignment, dense matches):
// bilinear samples of float maps, a flow's local Jacobian, and local affine
// maps fitted to point pairs. Network pixel convention (pixel (i, j) centred
// at x = j, y = i).
#pragma once

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <utility>
#include <vector>

namespace rgm {

// The bilinear blend of pixels x0/x1 of rows y0/y1 with weights fx, fy.
template <typename T>
inline T BlendBilinear(const cv::Mat& im, int x0, int y0, int x1, int y1, float fx, float fy) {
  const T* r0 = im.ptr<T>(y0);
  const T* r1 = im.ptr<T>(y1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x1]);
}

// Bilinear sample of a float image (T = float for CV_32F, cv::Vec2f for
// CV_32FC2) at network pixel (x, y), coordinates clamped to the image.
template <typename T>
inline T SampleBilinear(const cv::Mat& im, float x, float y) {
  x = std::min(std::max(x, 0.0f), static_cast<float>(im.cols - 1));
  y = std::min(std::max(y, 0.0f), static_cast<float>(im.rows - 1));
  const int x0 = std::min(static_cast<int>(x), std::max(im.cols - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(im.rows - 2, 0));
  const int x1 = std::min(x0 + 1, im.cols - 1), y1 = std::min(y0 + 1, im.rows - 1);
  return BlendBilinear<T>(im, x0, y0, x1, y1, x - x0, y - y0);
}

// SampleBilinear<float> where 0 <= x < cols - 1 and 0 <= y < rows - 1 (the
// same value, without the clamping).
inline float SampleBilinearInside(const cv::Mat& im, float x, float y) {
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  return BlendBilinear<float>(im, x0, y0, x0 + 1, y0 + 1, x - x0, y - y0);
}

// Local affine map of a dense flow at p (network pixels): J = I + d flow / d p
// by central differences over +-step pixels (clipped at the borders),
// row-major [a b; c d].
cv::Matx22f FlowJacobian(const cv::Mat& flow, float x, float y, float step);

// The same for a flow given by its value at integer pixels, flow_at(ix, iy),
// on a cols x rows image.
template <typename FlowAt>
cv::Matx22f FlowJacobianAt(const FlowAt& flow_at, int cols, int rows, float x, float y, float step) {
  const auto pixel = [&](float v, int n) { return std::min(std::max(static_cast<int>(std::lround(v)), 0), n - 1); };
  const int xl = pixel(x - step, cols), xr = pixel(x + step, cols), yc = pixel(y, rows);
  const int yu = pixel(y - step, rows), yd = pixel(y + step, rows), xc = pixel(x, cols);
  cv::Matx22f j = cv::Matx22f::eye();
  if (xr > xl) {
    const cv::Vec2f fl = flow_at(xl, yc), fr = flow_at(xr, yc);
    j(0, 0) += (fr[0] - fl[0]) / static_cast<float>(xr - xl);
    j(1, 0) += (fr[1] - fl[1]) / static_cast<float>(xr - xl);
  }
  if (yd > yu) {
    const cv::Vec2f fu = flow_at(xc, yu), fd = flow_at(xc, yd);
    j(0, 1) += (fd[0] - fu[0]) / static_cast<float>(yd - yu);
    j(1, 1) += (fd[1] - fu[1]) / static_cast<float>(yd - yu);
  }
  return j;
}

// Local affine maps between two images fitted to known point pairs (A -> B,
// any consistent pixel convention): at a point of A, the least-squares
// affine map of the pairs within a radius. For windows where no dense flow
// is at hand (matches chained through other images, tracks).
class LocalAffineField {
 public:
  LocalAffineField(std::vector<std::pair<cv::Point2f, cv::Point2f>> pairs, double radius);
  // The linear part at (x, y) from at least min_neighbours pairs; false when
  // there are fewer or the fit is degenerate (or flips / scales beyond 20x).
  bool At(float x, float y, int min_neighbours, cv::Matx22f* jacobian) const;

 private:
  int64_t Key(int64_t cx, int64_t cy) const { return (cy << 32) ^ (cx & 0xffffffff); }
  std::vector<std::pair<cv::Point2f, cv::Point2f>> pairs_;
  double radius_;
  std::unordered_map<int64_t, std::vector<int>> grid_;
};

}  // namespace rgm
