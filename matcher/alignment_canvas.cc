// The alignment's geometry: homography helpers, the canvas two images are
// matched on, and the geometric support of a set of matches.
#include "matcher/alignment.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <limits>
#include <ATen/Parallel.h>
#include <torch/torch.h>

#include "util/image_io.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/profile.h"

#include "matcher/alignment_internal.h"

namespace rgm {
namespace alignment_internal {

cv::Point2d Apply(const cv::Matx33d& h, const cv::Point2d& p) {
  const cv::Vec3d v = h * cv::Vec3d(p.x, p.y, 1.0);
  return {v[0] / v[2], v[1] / v[2]};
}

// The corners of an image's pixel area (network pixels: centres at integers).
std::vector<cv::Point2f> Corners(const cv::Size& s) {
  const float w = static_cast<float>(s.width) - 0.5f, h = static_cast<float>(s.height) - 0.5f;
  return {{-0.5f, -0.5f}, {w, -0.5f}, {w, h}, {-0.5f, h}};
}

// The local affine map of h at p: columns d h / dx, d h / dy.
std::pair<cv::Point2d, cv::Point2d> LocalJacobian(const cv::Matx33d& h, const cv::Point2d& p) {
  const double d = 0.5;
  const cv::Point2d x0 = Apply(h, p + cv::Point2d(-d, 0)), x1 = Apply(h, p + cv::Point2d(d, 0));
  const cv::Point2d y0 = Apply(h, p + cv::Point2d(0, -d)), y1 = Apply(h, p + cv::Point2d(0, d));
  return {(x1 - x0) / (2 * d), (y1 - y0) / (2 * d)};
}

// Area scale of a homography at a point (its Jacobian's determinant, square-rooted).
double LocalScale(const cv::Matx33d& h, const cv::Point2d& p) {
  const auto [jx, jy] = LocalJacobian(h, p);
  return std::sqrt(std::abs(jx.x * jy.y - jx.y * jy.x));
}

// The turn of the similarity nearest to h's local map at p, in degrees.
double LocalRotationDeg(const cv::Matx33d& h, const cv::Point2d& p) {
  const auto [jx, jy] = LocalJacobian(h, p);
  return std::atan2(jx.y - jy.x, jx.x + jy.y) * 180.0 / CV_PI;
}

// The quadrilateral of `other` (its corners through `frame_from_other`)
// clipped to the frame's rectangle; empty when it folds or lies behind.
std::vector<cv::Point2f> Overlap(const cv::Size& frame, const cv::Size& other, const cv::Matx33d& frame_from_other) {
  std::vector<cv::Point2f> quad;
  for (const cv::Point2f& c : Corners(other)) {
    const cv::Vec3d v = frame_from_other * cv::Vec3d(c.x, c.y, 1.0);
    if (v[2] <= 1e-9) return {};
    quad.emplace_back(static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2]));
  }
  if (!cv::isContourConvex(quad)) return {};
  std::vector<cv::Point2f> clipped;
  cv::intersectConvexConvex(quad, Corners(frame), clipped, true);
  return clipped;
}

// The mean of the points (not empty).
cv::Point2f Centroid(const std::vector<cv::Point2f>& points) {
  cv::Point2f centre(0, 0);
  for (const auto& p : points) centre += p;
  return centre * (1.0f / static_cast<float>(points.size()));
}

// Whether a homography B -> A is plausible between two photographs: no
// fold, the overlap not vanishing, the scale change within bounds.
bool Plausible(const cv::Matx33d& a_from_b, const cv::Size& size_a, const cv::Size& size_b, double max_scale) {
  if (std::abs(cv::determinant(a_from_b)) < 1e-12) return false;
  const std::vector<cv::Point2f> in_a = Overlap(size_a, size_b, a_from_b);
  const std::vector<cv::Point2f> in_b = Overlap(size_b, size_a, a_from_b.inv());
  if (in_a.size() < 3 || in_b.size() < 3) return false;
  if (cv::contourArea(in_a) < 0.01 * size_a.area() || cv::contourArea(in_b) < 0.01 * size_b.area()) return false;
  const double s = LocalScale(a_from_b, Centroid(in_b));
  return s < max_scale && s > 1.0 / max_scale;
}

// Homography B -> A by RANSAC from matched points; inliers counted.
AlignmentHypothesis FitHomography(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                                  double threshold, const std::string& source) {
  AlignmentHypothesis h;
  h.source = source;
  if (pa.size() < 8) return h;
  std::vector<uchar> mask;
  const cv::Mat m = cv::findHomography(pb, pa, cv::RANSAC, threshold, mask, 2000, 0.995);
  if (m.empty()) return h;
  h.a_from_b = cv::Matx33d(m);
  h.inliers = cv::countNonZero(mask);
  cv::Point2d sum(0, 0);
  for (size_t k = 0; k < pb.size(); ++k) {
    if (mask[k]) sum += cv::Point2d(pb[k]);
  }
  if (h.inliers > 0) h.centre_b = sum * (1.0 / h.inliers);
  return h;
}

cv::Ptr<cv::Feature2D> MakeDetector(const AlignmentOptions& o) {
  switch (o.features) {
    case AlignmentFeatures::kSift:
      return cv::SIFT::create(o.max_features, 3, o.sift_contrast_threshold);
    case AlignmentFeatures::kOrb:
      return cv::ORB::create(o.max_features);
    case AlignmentFeatures::kAkaze: {
      auto akaze = cv::AKAZE::create();
      akaze->setThreshold(0.0005);
      return akaze;
    }
    case AlignmentFeatures::kNone:
      break;
  }
  return nullptr;
}

}  // namespace alignment_internal

using alignment_internal::Apply;
using alignment_internal::Corners;
using alignment_internal::LocalJacobian;
using alignment_internal::LocalScale;
using alignment_internal::LocalRotationDeg;
using alignment_internal::Overlap;
using alignment_internal::Centroid;
using alignment_internal::Plausible;
using alignment_internal::FitHomography;
using alignment_internal::MakeDetector;

AlignedCanvas MakeAlignedCanvas(const cv::Size& size_a, const cv::Size& size_b, const cv::Matx33d& a_from_b,
                                int max_side) {
  AlignedCanvas canvas;
  // B's content is smaller where one of its pixels covers more than one of A's:
  // then B is magnified into A's frame, else A into B's.
  const std::vector<cv::Point2f> in_b = Overlap(size_b, size_a, a_from_b.inv());
  cv::Point2f centre_b(size_b.width / 2.0f, size_b.height / 2.0f);
  if (!in_b.empty()) {
    centre_b = {0, 0};
    for (const auto& p : in_b) centre_b += p;
    centre_b *= 1.0f / static_cast<float>(in_b.size());
  }
  canvas.frame_a = LocalScale(a_from_b, centre_b) >= 1.0;
  const cv::Size frame = canvas.frame_a ? size_a : size_b;
  const cv::Matx33d frame_from_other = canvas.frame_a ? a_from_b : a_from_b.inv();
  const std::vector<cv::Point2f> overlap =
      Overlap(frame, canvas.frame_a ? size_b : size_a, frame_from_other);
  cv::Rect2f box(-0.5f, -0.5f, static_cast<float>(frame.width), static_cast<float>(frame.height));
  if (overlap.size() >= 3) {
    float x0 = overlap[0].x, x1 = x0, y0 = overlap[0].y, y1 = y0;
    for (const cv::Point2f& p : overlap) x0 = std::min(x0, p.x), x1 = std::max(x1, p.x), y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
    box = cv::Rect2f(x0, y0, x1 - x0, y1 - y0) & box;
  }
  const int side = max_side > 0 ? max_side : std::max(frame.width, frame.height);
  const double k = side / std::max<double>(std::max(box.width, box.height), 1.0);
  canvas.size = {std::max(8, static_cast<int>(std::lround(box.width * k))),
                 std::max(8, static_cast<int>(std::lround(box.height * k)))};
  // Canvas pixel c from frame pixel p: c + 0.5 = k (p - box corner), the box's corner at -0.5.
  const double tx = -k * box.x - 0.5, ty = -k * box.y - 0.5;
  const cv::Matx33d canvas_from_frame(k, 0, tx, 0, k, ty, 0, 0, 1);
  const cv::Matx33d canvas_from_other = canvas_from_frame * frame_from_other;
  canvas.canvas_from_a = canvas.frame_a ? canvas_from_frame : canvas_from_other;
  canvas.canvas_from_b = canvas.frame_a ? canvas_from_other : canvas_from_frame;
  return canvas;
}

cv::Mat RenderOnCanvas(const cv::Mat& image, const cv::Matx33d& canvas_from_image, const cv::Size& canvas) {
  // Reduced first where the warp shrinks the image (warpPerspective samples, it does not average).
  cv::Point2d centre = Apply(canvas_from_image.inv(), cv::Point2d(canvas.width / 2.0, canvas.height / 2.0));
  const double s = LocalScale(canvas_from_image, centre);
  cv::Mat source = image;
  cv::Matx33d warp = canvas_from_image;
  if (s < 0.7) {
    cv::resize(image, source, cv::Size(), s, s, cv::INTER_AREA);
    const double fx = static_cast<double>(source.cols) / image.cols, fy = static_cast<double>(source.rows) / image.rows;
    // Reduced pixel r + 0.5 = f (p + 0.5).
    const cv::Matx33d reduced_from_image(fx, 0, 0.5 * fx - 0.5, 0, fy, 0.5 * fy - 0.5, 0, 0, 1);
    warp = canvas_from_image * reduced_from_image.inv();
  }
  cv::Mat out;
  cv::warpPerspective(source, out, cv::Mat(warp), canvas, cv::INTER_LINEAR, cv::BORDER_REFLECT101);
  return out;
}

int GeometricSupport(const std::vector<Correspondence>& matches, double max_error) {
  if (matches.size() < 8) return 0;
  const size_t n = matches.size(), step = std::max<size_t>(1, (n + 1999) / 2000);
  std::vector<cv::Point2f> p, q;
  for (size_t k = 0; k < n; k += step) {
    p.emplace_back(matches[k].x1, matches[k].y1);
    q.emplace_back(matches[k].x2, matches[k].y2);
  }
  if (p.size() < 8) return 0;
  std::vector<uchar> mask;
  const cv::Mat f = cv::findFundamentalMat(p, q, cv::FM_RANSAC, max_error, 0.999, 2000, mask);
  if (f.empty()) return 0;
  return static_cast<int>(std::lround(cv::countNonZero(mask) * static_cast<double>(n) / p.size()));
}

}  // namespace rgm
