#include "matcher/alignment.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <unordered_set>
#include <limits>
#include <ATen/Parallel.h>
#include <torch/torch.h>

#include "util/image_io.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/profile.h"

namespace rgm {

const ChoiceTable<AlignmentFeatures>& AlignmentFeaturesChoices() {
  static const ChoiceTable<AlignmentFeatures> table = {{"none", AlignmentFeatures::kNone},
                                                       {"sift", AlignmentFeatures::kSift},
                                                       {"orb", AlignmentFeatures::kOrb},
                                                       {"akaze", AlignmentFeatures::kAkaze}};
  return table;
}

void AlignmentOptions::Check() const {
  CheckOption(min_support >= 0, "Alignment.min_support", min_support, "must not be negative");
  CheckOption(max_features >= 8, "Alignment.max_features", max_features, "must be at least 8");
  CheckOption(feature_image_size >= 64, "Alignment.feature_image_size", feature_image_size, "must be at least 64");
  CheckOption(min_inliers >= 4, "Alignment.min_inliers", min_inliers, "must be at least 4");
  CheckOption(max_hypotheses >= 1, "Alignment.max_hypotheses", max_hypotheses, "must be at least 1");
  CheckOption(min_scale_change >= 1, "Alignment.min_scale_change", min_scale_change, "must be at least 1");
  CheckOption(min_rotation_deg >= 0, "Alignment.min_rotation_deg", min_rotation_deg, "must not be negative");
  CheckOption(sift_contrast_threshold > 0, "Alignment.sift_contrast_threshold", sift_contrast_threshold,
              "must be positive");
  CheckOption(min_seeds == 0 || min_seeds >= 8, "Alignment.min_seeds", min_seeds, "must be 0 (no seeds) or at least 8");
  CheckOption(seed_radius > 0, "Alignment.seed_radius", seed_radius, "must be positive");
  CheckOption(search_scales >= 0 && search_scales <= 8, "Alignment.search_scales", search_scales, "must be in [0, 8]");
  CheckOption(search_min_inliers >= 3, "Alignment.search_min_inliers", search_min_inliers, "must be at least 3");
  CheckOption(grow_rounds >= 0, "Alignment.grow_rounds", grow_rounds, "must not be negative");
  CheckOption(grow_radius > 0, "Alignment.grow_radius", grow_radius, "must be positive");
  CheckOption(seed_max_turn_spread > 0 && seed_max_turn_spread <= 180, "Alignment.seed_max_turn_spread",
              seed_max_turn_spread, "must be in (0, 180]");
  RGM_CHECK(support_max_error > 0 && ratio > 0 && ratio <= 1 && ransac_error > 0 && max_scale > 1)
      << "AlignmentOptions: support_max_error, ratio, ransac_error or max_scale out of range";  // not flags
}

namespace {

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

}  // namespace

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

namespace {
// The columns of the k largest scores of each row of [n, m] (float32 or
// bfloat16), in no particular order: one pass a row, a candidate list of k
// (LibTorch's topk sorts a heap per row, ~3x slower here).
template <typename T>
std::vector<int> TopColumns(const torch::Tensor& scores, int k) {
  const int64_t n = scores.size(0), m = scores.size(1);
  TORCH_CHECK(k >= 1 && k <= 8 && k <= m, "TopColumns: 1 to 8 columns of at most the row's ", m, ", not ", k);
  const torch::Tensor c = scores.contiguous();
  const T* data = c.data_ptr<T>();
  std::vector<int> out(static_cast<size_t>(n * k));
  at::parallel_for(0, n, 64, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const T* row = data + i * m;
      float value[8];
      int column[8], held = 0, low = 0;  // low: the smallest held value's slot
      for (int64_t j = 0; j < m; ++j) {
        const float v = static_cast<float>(row[j]);
        if (held < k) {
          value[held] = v, column[held] = static_cast<int>(j);
          if (++held == k) {
            for (int t = 1; t < k; ++t) low = value[t] < value[low] ? t : low;
          }
          continue;
        }
        if (v <= value[low]) continue;
        value[low] = v, column[low] = static_cast<int>(j);
        for (int t = 0; t < k; ++t) low = value[t] < value[low] ? t : low;
      }
      for (int t = 0; t < k; ++t) out[static_cast<size_t>(i * k + t)] = column[t];
    }
  });
  return out;
}
}  // namespace

std::vector<std::pair<int, int>> MatchDescriptors(const cv::Mat& a, const cv::Mat& b, double ratio, bool cross_check,
                                                  bool bfloat16) {
  std::vector<std::pair<int, int>> out;
  if (a.rows < 1 || b.rows < 2 || a.cols != b.cols || a.type() != b.type()) return out;
  if (!a.isContinuous() || !b.isContinuous()) return MatchDescriptors(a.clone(), b.clone(), ratio, cross_check, bfloat16);
  std::vector<int> best_b(a.rows, -1), best_a(b.rows, -1);
  std::vector<char> passes(a.rows, 0);
  if (a.type() == CV_32F) {
    // |x - y|^2 = 2 - 2 x.y for unit vectors: the nearest is the largest dot product. In blocks of
    // rows, so that the score matrix stays small, on the matrix-product library LibTorch uses. In
    // bfloat16 the products only choose each row's candidates (4): their dot products in float32
    // decide the ratio test.
    torch::NoGradGuard no_grad;
    const torch::Tensor tb = torch::from_blob(const_cast<float*>(b.ptr<float>()), {b.rows, b.cols}, torch::kFloat32);
    const torch::Tensor tb_t = bfloat16 ? tb.to(torch::kBFloat16).t() : tb.t();
    const int block = 2048, candidates = std::min<int>(bfloat16 ? 4 : 2, b.rows);
    const auto distance = [](double dot) { return std::sqrt(std::max(0.0, 2.0 - 2.0 * dot)); };
    for (int r0 = 0; r0 < a.rows; r0 += block) {
      const int n = std::min(block, a.rows - r0);
      torch::Tensor ta = torch::from_blob(const_cast<float*>(a.ptr<float>(r0)), {n, a.cols}, torch::kFloat32);
      if (bfloat16) ta = ta.to(torch::kBFloat16);
      const torch::Tensor scores = torch::mm(ta, tb_t);
      const std::vector<int> columns =
          bfloat16 ? TopColumns<c10::BFloat16>(scores, candidates) : TopColumns<float>(scores, candidates);
      for (int i = 0; i < n; ++i) {
        const float* x = a.ptr<float>(r0 + i);
        double top[2] = {-2, -2};
        int top_j = -1;
        for (int c = 0; c < candidates; ++c) {
          const int j = columns[static_cast<size_t>(i) * candidates + c];
          const float* y = b.ptr<float>(j);
          double dot = 0;
          for (int d = 0; d < a.cols; ++d) dot += static_cast<double>(x[d]) * y[d];
          if (dot > top[0]) {
            top[1] = top[0];
            top[0] = dot;
            top_j = j;
          } else if (dot > top[1]) {
            top[1] = dot;
          }
        }
        best_b[r0 + i] = top_j;
        passes[r0 + i] = distance(top[0]) < ratio * distance(top[1]);
      }
    }
    if (cross_check) {
      // The nearest row of a for each row of b that some row passing the ratio test chose: one
      // product of those rows (a few hundred) against all of a, not a maximum over every column.
      std::vector<int64_t> chosen;
      std::vector<char> seen(b.rows, 0);
      for (int i = 0; i < a.rows; ++i) {
        if (passes[i] && !seen[best_b[i]]) seen[best_b[i]] = 1, chosen.push_back(best_b[i]);
      }
      if (!chosen.empty()) {
        torch::Tensor ta = torch::from_blob(const_cast<float*>(a.ptr<float>()), {a.rows, a.cols}, torch::kFloat32);
        torch::Tensor rows = tb.index_select(0, torch::tensor(chosen, torch::kInt64));
        if (bfloat16) ta = ta.to(torch::kBFloat16), rows = rows.to(torch::kBFloat16);
        const torch::Tensor arg = std::get<1>(torch::mm(rows, ta.t()).max(1)).contiguous();
        const auto arg_a = arg.accessor<int64_t, 1>();
        for (size_t k = 0; k < chosen.size(); ++k) best_a[chosen[k]] = static_cast<int>(arg_a[k]);
      }
    }
  } else {
    std::vector<std::vector<cv::DMatch>> knn;
    cv::BFMatcher(cv::NORM_HAMMING).knnMatch(a, b, knn, 2);
    for (const auto& k : knn) {
      if (k.size() < 2) continue;
      best_b[k[0].queryIdx] = k[0].trainIdx;
      passes[k[0].queryIdx] = k[0].distance < ratio * k[1].distance;
    }
    if (cross_check) {
      std::vector<cv::DMatch> back;
      cv::BFMatcher(cv::NORM_HAMMING).match(b, a, back);
      for (const cv::DMatch& m : back) best_a[m.queryIdx] = m.trainIdx;
    }
  }
  for (int i = 0; i < a.rows; ++i) {
    if (!passes[i] || best_b[i] < 0) continue;
    if (cross_check && best_a[best_b[i]] != i) continue;
    out.emplace_back(i, best_b[i]);
  }
  return out;
}

FeaturePairs SeedsOf(const FeaturePairs& m, double max_error, int min_seeds, double max_turn_spread_deg) {
  FeaturePairs out;
  if (m.size() < 8 || static_cast<int>(m.size()) < min_seeds) return out;
  // The turns between the two keypoints of the matches, and the densest window of them (Lowe's
  // orientation consistency): right matches share the pair's turn, give or take the viewpoint's
  // distortion; wrong ones scatter. The fundamental matrix is fitted to the matches inside, where
  // right ones are a share large enough for RANSAC's trials to find them.
  const size_t n = m.size();
  std::vector<double> turn(n);
  for (size_t k = 0; k < n; ++k) turn[k] = m.angle_b[k] - m.angle_a[k];
  const auto apart = [](double u, double v) { return std::abs(std::remainder(u - v, 360.0)); };
  size_t centre = 0, most = 0;
  for (size_t k = 0; k < n; ++k) {
    size_t count = 0;
    for (size_t l = 0; l < n; ++l) count += apart(turn[k], turn[l]) <= max_turn_spread_deg ? 1 : 0;
    if (count > most) most = count, centre = k;
  }
  std::vector<size_t> kept;
  std::vector<cv::Point2f> pa, pb;
  for (size_t k = 0; k < n; ++k) {
    if (apart(turn[k], turn[centre]) > max_turn_spread_deg) continue;
    kept.push_back(k);
    pa.push_back(m.a[k]);
    pb.push_back(m.b[k]);
  }
  if (kept.size() < 8 || static_cast<int>(kept.size()) < min_seeds) return out;
  std::vector<uchar> mask;
  const cv::Mat f = cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, max_error, 0.999, 10000, mask);
  if (f.empty() || cv::countNonZero(mask) < min_seeds) return out;
  for (size_t i = 0; i < kept.size(); ++i) {
    const size_t k = kept[i];
    if (mask[i]) out.Add(m.a[k], m.b[k], m.size_a[k], m.size_b[k], m.angle_a[k], m.angle_b[k]);
  }
  return out;
}

namespace {

// The scale of a predicted match's maps: the original resolution up to
// kMaxPredictedSide px on the longer side (a 24-megapixel pair's full-size
// maps would hold ~700 MB), reduced beyond.
constexpr int kMaxPredictedSide = 2048;
double PredictedScale(const cv::Size& size) {
  return std::min(1.0, static_cast<double>(kMaxPredictedSide) / std::max(size.width, size.height));
}
cv::Size Scaled(const cv::Size& size, double s) {
  return {std::max(1, static_cast<int>(std::lround(size.width * s))), std::max(1, static_cast<int>(std::lround(size.height * s)))};
}

// One direction of a predicted match, src -> dst: discs in src (original
// pixels) around each point, of radius[k], the flow of its local linear map
// (dst_k + maps[k] (p - src_k)). The flow reaches `margin` px beyond the
// disc (where the certainty is 0), so that the look-up's Jacobian by central
// differences sees the same map at its rim. Overlapping discs: the nearest
// point's map. The maps are `flow` and `certainty`'s size, the source
// reduced by s_src (1: original pixels), the flow in the target's pixels
// reduced by s_dst, as FlowField reads working maps.
void FillPredicted(const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst,
                   const std::vector<cv::Matx22d>& maps, const std::vector<double>& radius, int margin,
                   const cv::Vec2d& s_src, const cv::Vec2d& s_dst, cv::Mat* flow, cv::Mat* certainty) {
  cv::Mat nearest(flow->size(), CV_32F, cv::Scalar(std::numeric_limits<float>::max()));
  for (size_t k = 0; k < src.size(); ++k) {
    const cv::Matx22d& m = maps[k];
    const double reach = radius[k] + margin;
    // Map pixel u is original pixel (u + 0.5) / s - 0.5.
    const auto lo = [&](double v, double s, int n) { return std::clamp(static_cast<int>(std::floor((v - reach + 0.5) * s - 0.5)), 0, n - 1); };
    const auto hi = [&](double v, double s, int n) { return std::clamp(static_cast<int>(std::ceil((v + reach + 0.5) * s - 0.5)), 0, n - 1); };
    const int x0 = lo(src[k].x, s_src[0], flow->cols), x1 = hi(src[k].x, s_src[0], flow->cols);
    const int y0 = lo(src[k].y, s_src[1], flow->rows), y1 = hi(src[k].y, s_src[1], flow->rows);
    for (int v = y0; v <= y1; ++v) {
      auto* f = flow->ptr<cv::Vec2f>(v);
      float* w = certainty->ptr<float>(v);
      float* near = nearest.ptr<float>(v);
      const double y = (v + 0.5) / s_src[1] - 0.5;
      for (int u = x0; u <= x1; ++u) {
        const double x = (u + 0.5) / s_src[0] - 0.5;
        const double dx = x - src[k].x, dy = y - src[k].y, d = std::hypot(dx, dy);
        if (d > reach || d >= near[u]) continue;
        near[u] = static_cast<float>(d);
        const double qx = dst[k].x + m(0, 0) * dx + m(0, 1) * dy, qy = dst[k].y + m(1, 0) * dx + m(1, 1) * dy;
        f[u] = {static_cast<float>((qx + 0.5) * s_dst[0] - 0.5 - u), static_cast<float>((qy + 0.5) * s_dst[1] - 0.5 - v)};
        w[u] = d <= radius[k] ? 1.0f : 0.0f;
      }
    }
  }
}

// One direction's maps of a predicted match: the full-resolution ones or the
// working ones, whichever it holds (`full`).
struct PredictedMaps {
  cv::Mat *flow, *certainty;
};
PredictedMaps MapsOf(DenseMatch* m, bool ab, bool full) {
  if (ab) return full ? PredictedMaps{&m->flow_ab, &m->certainty_ab} : PredictedMaps{&m->work_flow_ab, &m->work_certainty_ab};
  return full ? PredictedMaps{&m->flow_ba, &m->certainty_ba} : PredictedMaps{&m->work_flow_ba, &m->work_certainty_ba};
}

// A dense match of both directions for A and B, certainty 0 everywhere: at
// the original resolution, or as working maps where PredictedScale reduces.
DenseMatch EmptyMatch(const cv::Size& size_a, const cv::Size& size_b) {
  DenseMatch m;
  m.size_a = size_a;
  m.size_b = size_b;
  const double sa = PredictedScale(size_a), sb = PredictedScale(size_b);
  const bool full = sa == 1.0 && sb == 1.0;
  m.work_a = Scaled(size_a, sa);
  m.work_b = Scaled(size_b, sb);
  for (const bool ab : {true, false}) {
    const PredictedMaps maps = MapsOf(&m, ab, full);
    const cv::Size size = ab ? m.work_a : m.work_b;
    *maps.flow = cv::Mat(size, CV_32FC2, cv::Scalar(0, 0));
    *maps.certainty = cv::Mat(size, CV_32F, cv::Scalar(0));
  }
  return m;
}

// One direction's points (src -> dst), their local maps and disc radii.
struct Predictions {
  std::vector<cv::Point2f> src, dst;
  std::vector<cv::Matx22d> maps;
  std::vector<double> radius;
};

// FillPredicted into both directions' maps of `m` (made by EmptyMatch), at
// the scales FlowField reads them with.
void FillBoth(DenseMatch* m, const Predictions& ab, const Predictions& ba, int margin) {
  const bool full = !m->flow_ab.empty();
  const auto scale = [&](const cv::Size& work, const cv::Size& size) {
    return full ? cv::Vec2d(1, 1)
                : cv::Vec2d(static_cast<double>(work.width) / size.width, static_cast<double>(work.height) / size.height);
  };
  const cv::Vec2d sa = scale(m->work_a, m->size_a), sb = scale(m->work_b, m->size_b);
  const PredictedMaps to_b = MapsOf(m, true, full), to_a = MapsOf(m, false, full);
  FillPredicted(ab.src, ab.dst, ab.maps, ab.radius, margin, sa, sb, to_b.flow, to_b.certainty);
  FillPredicted(ba.src, ba.dst, ba.maps, ba.radius, margin, sb, sa, to_a.flow, to_a.certainty);
}

// Matches of the anchors a pair does not use yet, found in `predicted`; they
// are appended to *matches (an anchor of either image in one match only).
// Returns how many.
int AddUnused(const DenseMatch& predicted, const AnchorPoints& anchors_a, const AnchorPoints& anchors_b,
              const RefinementImage& image_a, const RefinementImage& image_b, const AnchorOptions& anchors,
              const RefinementOptions& refinement, std::vector<Correspondence>* matches) {
  AnchorOptions o = anchors;
  o.min_certainty = 0.5;  // the discs (certainty 1), nothing outside them (0)
  o.keep_unsnapped = false;
  const std::vector<Correspondence> found =
      MatchAnchors(predicted, anchors_a, anchors_b, image_a, image_b, o, refinement, nullptr);
  std::unordered_set<uint64_t> used_a, used_b;
  for (const Correspondence& c : *matches) {
    used_a.insert(ExactPointKey(c.x1, c.y1));
    used_b.insert(ExactPointKey(c.x2, c.y2));
  }
  int added = 0;
  for (const Correspondence& c : found) {
    if (!used_a.insert(ExactPointKey(c.x1, c.y1)).second) continue;
    if (!used_b.insert(ExactPointKey(c.x2, c.y2)).second) continue;
    matches->push_back(c);
    ++added;
  }
  return added;
}

}  // namespace

DenseMatch SeededMatch(const FeaturePairs& seeds, const cv::Size& size_a, const cv::Size& size_b,
                       double radius_factor) {
  DenseMatch m = EmptyMatch(size_a, size_b);
  // Keypoint angles are those of image directions (x right, y down): B turns by their difference.
  const auto similarities = [&](const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst,
                                const std::vector<float>& size_src, const std::vector<float>& size_dst,
                                const std::vector<float>& angle_src, const std::vector<float>& angle_dst) {
    Predictions p{src, dst, {}, {}};
    for (size_t k = 0; k < src.size(); ++k) {
      const double turn = (angle_dst[k] - angle_src[k]) * CV_PI / 180;
      const double scale = size_dst[k] / std::max(size_src[k], 1e-3f);
      const double c = scale * std::cos(turn), s = scale * std::sin(turn);
      p.maps.push_back({c, -s, s, c});
      p.radius.push_back(std::clamp(radius_factor * size_src[k], 16.0, 48.0));
    }
    return p;
  };
  FillBoth(&m, similarities(seeds.a, seeds.b, seeds.size_a, seeds.size_b, seeds.angle_a, seeds.angle_b),
           similarities(seeds.b, seeds.a, seeds.size_b, seeds.size_a, seeds.angle_b, seeds.angle_a), 16);
  return m;
}

DenseMatch GrownMatch(const std::vector<Correspondence>& matches, const cv::Size& size_a, const cv::Size& size_b,
                      double radius, double neighbour_radius, int min_neighbours) {
  DenseMatch m = EmptyMatch(size_a, size_b);
  std::vector<cv::Point2f> pa, pb;
  for (const Correspondence& c : matches) {
    pa.emplace_back(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
    pb.emplace_back(FromColmapPixel(c.x2), FromColmapPixel(c.y2));
  }
  // Each match with its neighbours' local affine map.
  const auto fitted = [&](const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst) {
    std::vector<std::pair<cv::Point2f, cv::Point2f>> known;
    for (size_t k = 0; k < src.size(); ++k) known.push_back({src[k], dst[k]});
    const LocalAffineField field(std::move(known), neighbour_radius);
    Predictions p;
    for (size_t k = 0; k < src.size(); ++k) {
      cv::Matx22f j;
      if (!field.At(src[k].x, src[k].y, min_neighbours, &j)) continue;
      p.src.push_back(src[k]);
      p.dst.push_back(dst[k]);
      p.maps.emplace_back(j(0, 0), j(0, 1), j(1, 0), j(1, 1));
      p.radius.push_back(radius);
    }
    return p;
  };
  FillBoth(&m, fitted(pa, pb), fitted(pb, pa), 16);
  return m;
}

PairAligner::PairAligner(const AlignmentOptions& options)
    : options_(options), features_(int64_t{256} << 20, [](const Features& f) {
        return static_cast<int64_t>(f.points.size() * sizeof(cv::Point2f) + f.descriptors.total() * f.descriptors.elemSize());
      }),
      search_views_(int64_t{256} << 20, [](const SearchViews& v) {
        int64_t bytes = 0;
        for (const auto* maps : {&v.turned, &v.reduced}) {
          for (const SearchMap& m : *maps) {
            bytes += m.descriptors.numel() * 4 + static_cast<int64_t>(m.points.size() * sizeof(cv::Point2f));
          }
        }
        return bytes;
      }) {
  options_.Check();
}

std::shared_ptr<const PairAligner::Features> PairAligner::FeaturesOf(const ImageView& image) {
  const auto detect = [&] {
    ProfileScope scope("./features");
    Features f;
    cv::Mat grey = ToRgb8(image.pixels);
    cv::cvtColor(grey, grey, cv::COLOR_RGB2GRAY);
    const double s = std::min(1.0, static_cast<double>(options_.feature_image_size) / std::max(grey.cols, grey.rows));
    if (s < 1.0) cv::resize(grey, grey, cv::Size(), s, s, cv::INTER_AREA);
    const double fx = static_cast<double>(grey.cols) / image.pixels.cols;
    const double fy = static_cast<double>(grey.rows) / image.pixels.rows;
    std::vector<cv::KeyPoint> keypoints;
    MakeDetector(options_)->detectAndCompute(grey, cv::noArray(), keypoints, f.descriptors);
    for (const cv::KeyPoint& k : keypoints) {
      f.points.emplace_back(static_cast<float>((k.pt.x + 0.5) / fx - 0.5), static_cast<float>((k.pt.y + 0.5) / fy - 0.5));
      f.sizes.push_back(static_cast<float>(k.size / std::sqrt(fx * fy)));
      f.angles.push_back(k.angle);
    }
    if (f.descriptors.type() == CV_32F) {
      // RootSIFT (Arandjelovic and Zisserman; COLMAP's default): the square root of the L1-normalised
      // descriptor, of unit length, so that dot products rank as distances do.
      for (int r = 0; r < f.descriptors.rows; ++r) {
        float* d = f.descriptors.ptr<float>(r);
        double sum = 0;
        for (int c = 0; c < f.descriptors.cols; ++c) sum += std::abs(d[c]);
        const double inv = sum > 0 ? 1.0 / sum : 0.0;
        for (int c = 0; c < f.descriptors.cols; ++c) d[c] = static_cast<float>(std::sqrt(std::abs(d[c]) * inv));
      }
    }
    return f;
  };
  if (image.name.empty()) return std::make_shared<const Features>(detect());
  std::ostringstream key;
  key << image.name << '\n' << image.pixels.cols << 'x' << image.pixels.rows;
  return features_.Get(key.str(), detect);
}

FeaturePairs PairAligner::FeaturePairsOf(const ImageView& a, const ImageView& b) {
  FeaturePairs out;
  if (options_.features == AlignmentFeatures::kNone) return out;
  ProfileScope scope("./feature matches");
  const auto fa = FeaturesOf(a), fb = FeaturesOf(b);
  for (const auto& [i, j] : MatchDescriptors(fa->descriptors, fb->descriptors, options_.ratio, options_.cross_check, bfloat16_)) {
    out.Add(fa->points[i], fb->points[j], fa->sizes[i], fb->sizes[j], fa->angles[i], fb->angles[j]);
  }
  return out;
}

std::vector<AlignmentHypothesis> PairAligner::Hypotheses(const ImageView& a, const ImageView& b,
                                                         const std::vector<Correspondence>& matches) {
  return Hypotheses(a, b, matches, FeaturePairsOf(a, b));
}

std::vector<AlignmentHypothesis> PairAligner::Hypotheses(const ImageView& a, const ImageView& b,
                                                         const std::vector<Correspondence>& matches,
                                                         const FeaturePairs& features) {
  ProfileScope scope("./hypotheses");
  const cv::Size size_a = a.pixels.size(), size_b = b.pixels.size();
  const double threshold = options_.ransac_error * std::max(size_a.width, size_a.height);
  std::vector<AlignmentHypothesis> all;
  if (options_.from_matches) {
    std::vector<cv::Point2f> pa, pb;
    for (const Correspondence& c : matches) {
      pa.emplace_back(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
      pb.emplace_back(FromColmapPixel(c.x2), FromColmapPixel(c.y2));
    }
    all.push_back(FitHomography(pa, pb, threshold, "matches"));
  }
  if (options_.features != AlignmentFeatures::kNone) {
    all.push_back(FitHomography(features.a, features.b, threshold, ChoiceName(AlignmentFeaturesChoices(), options_.features)));
  }
  std::vector<AlignmentHypothesis> kept;
  for (AlignmentHypothesis& h : all) {
    if (h.inliers >= options_.min_inliers && Gate(size_a, size_b, &h)) kept.push_back(h);
  }
  std::stable_sort(kept.begin(), kept.end(), [](const auto& u, const auto& v) { return u.inliers > v.inliers; });
  if (static_cast<int>(kept.size()) > options_.max_hypotheses) kept.resize(options_.max_hypotheses);
  return kept;
}

bool PairAligner::Gate(const cv::Size& size_a, const cv::Size& size_b, AlignmentHypothesis* h) const {
  if (!Plausible(h->a_from_b, size_a, size_b, options_.max_scale)) return false;
  // Where the two images see the same thing: the inliers' mean (a
  // foreshortened pair's overlap polygon reaches far beyond them, to where
  // the homography's scale is another), as the network saw the pair: both
  // images at one longer side.
  h->scale = LocalScale(h->a_from_b, h->centre_b) * std::max(size_b.width, size_b.height) /
             std::max(size_a.width, size_a.height);
  h->rotation_deg = LocalRotationDeg(h->a_from_b, h->centre_b);
  const bool in_range = std::max(h->scale, 1.0 / h->scale) < options_.min_scale_change &&
                        std::abs(h->rotation_deg) < options_.min_rotation_deg;
  return !in_range;
}

DenseMatch PairAligner::MatchAligned(DenseMatcherInterface& matcher, const ImageView& a, const ImageView& b,
                                     const AlignmentHypothesis& h) {
  const AlignedCanvas canvas = MakeAlignedCanvas(a.pixels.size(), b.pixels.size(), h.a_from_b, matcher.WorkingMaxSide());
  // Unnamed: the canvases are new pixels, kept out of the matcher's per-image caches.
  ImageView ca, cb;
  {
    ProfileScope scope("./render");
    ca.pixels = RenderOnCanvas(a.pixels, canvas.canvas_from_a, canvas.size);
    cb.pixels = RenderOnCanvas(b.pixels, canvas.canvas_from_b, canvas.size);
  }
  DenseMatch inner;
  {
    ProfileScope scope("./network");
    inner = matcher.Match(ca, cb);
  }
  const bool full = !inner.flow_ab.empty();
  DenseMatch out;
  out.size_a = a.pixels.size();
  out.size_b = b.pixels.size();
  out.scale_a = inner.scale_a;
  out.scale_b = inner.scale_b;
  out.canvas_from_a = canvas.canvas_from_a;
  out.canvas_from_b = canvas.canvas_from_b;
  out.canvas = std::make_shared<const DenseMatch>(std::move(inner));
  if (full) out.MakeFullResolution();  // as the matcher was asked to
  return out;
}

namespace {

// The cells of a 1/8 feature map of `canvas` (as LocalFeatures returns them,
// row-major) whose centres, mapped back by `image_from_canvas`, lie inside the
// image of `size` by at least `margin` px (the image's own pixels): their
// descriptors (unit rows) and those centres.
void KeepInside(const cv::Mat& features, const cv::Size& canvas, const cv::Matx23d& image_from_canvas,
                const cv::Size& size, double margin, std::vector<float>* kept, std::vector<cv::Point2f>* points,
                int* dims) {
  const int w = std::max(1, canvas.width / 8), h = std::max(1, canvas.height / 8);
  RGM_CHECK(features.rows == w * h) << "search features: " << features.rows << " rows for " << w << "x" << h << " cells";
  *dims = features.cols;
  for (int i = 0; i < h; ++i) {
    for (int j = 0; j < w; ++j) {
      const double cx = 8 * j + 3.5, cy = 8 * i + 3.5;
      const double x = image_from_canvas(0, 0) * cx + image_from_canvas(0, 1) * cy + image_from_canvas(0, 2);
      const double y = image_from_canvas(1, 0) * cx + image_from_canvas(1, 1) * cy + image_from_canvas(1, 2);
      if (x < margin - 0.5 || y < margin - 0.5 || x > size.width - 0.5 - margin || y > size.height - 0.5 - margin) continue;
      const float* row = features.ptr<float>(i * w + j);
      double norm = 0;
      for (int c = 0; c < features.cols; ++c) norm += static_cast<double>(row[c]) * row[c];
      if (norm <= 0) continue;
      const float inv = static_cast<float>(1.0 / std::sqrt(norm));
      for (int c = 0; c < features.cols; ++c) kept->push_back(row[c] * inv);
      points->emplace_back(static_cast<float>(x), static_cast<float>(y));
    }
  }
}

}  // namespace

std::shared_ptr<const PairAligner::SearchViews> PairAligner::SearchViewsOf(DenseMatcherInterface& matcher,
                                                                       const ImageView& image) {
  const auto make = [&] {
    ProfileScope scope("./search features");
    SearchViews views;
    const cv::Mat rgb = ToRgb8(image.pixels);
    const cv::Size size = rgb.size();
    const int max_side = matcher.WorkingMaxSide() > 0 ? matcher.WorkingMaxSide() : std::max(size.width, size.height);
    const auto map_of = [&](const cv::Mat& canvas, const cv::Matx23d& image_from_canvas, double cell, double margin) {
      SearchMap m;
      m.cell = cell;
      std::vector<float> kept;
      int dims = 0;
      KeepInside(matcher.LocalFeatures({"", canvas}), canvas.size(), image_from_canvas, size, margin, &kept, &m.points,
                 &dims);
      m.descriptors = torch::from_blob(kept.data(), {static_cast<int64_t>(m.points.size()), dims}, torch::kFloat32).clone();
      return m;
    };
    // A view: the image turned by k * 45 degrees about its centre and scaled
    // to 1 / `reduction` of the size at which, so turned, it fills a canvas
    // of longer side max_side (the matcher's working size, so that it sees
    // the canvas as it is), in that canvas's corner; the rest of the canvas
    // filled by reflection and its cells, like those of a turned image's
    // corners, left out.
    const auto view = [&](int k, double reduction) {
      const double t = k * M_PI / 4, c = std::abs(std::cos(t)), sn = std::abs(std::sin(t));
      const double bw = c * size.width + sn * size.height, bh = sn * size.width + c * size.height;
      const double fill = static_cast<double>(max_side) / std::max(bw, bh), s = fill / reduction;
      const auto side = [](double v) { return std::max(8, static_cast<int>(std::lround(v))); };
      const cv::Size canvas(side(bw * fill), side(bh * fill)), box(side(bw * s), side(bh * s));
      cv::Mat small;
      cv::resize(rgb, small, cv::Size(side(size.width * s), side(size.height * s)), 0, 0, cv::INTER_AREA);
      const double sx = static_cast<double>(small.cols) / size.width, sy = static_cast<double>(small.rows) / size.height;
      // box_from_image = T(box centre) R(t) S(sx, sy) T(-image centre), pixel centres at integers.
      const double ct = std::cos(t), st = std::sin(t);
      const cv::Matx33d T1(1, 0, (box.width - 1) / 2.0, 0, 1, (box.height - 1) / 2.0, 0, 0, 1);
      const cv::Matx33d R(ct, -st, 0, st, ct, 0, 0, 0, 1);
      const cv::Matx33d S(sx, 0, 0, 0, sy, 0, 0, 0, 1);
      const cv::Matx33d T0(1, 0, -(size.width - 1) / 2.0, 0, 1, -(size.height - 1) / 2.0, 0, 0, 1);
      const cv::Matx33d box_from_image = T1 * R * S * T0;
      const cv::Matx33d image_from_small(1 / sx, 0, 0.5 / sx - 0.5, 0, 1 / sy, 0.5 / sy - 0.5, 0, 0, 1);
      cv::Mat turned, full;
      if (k == 0) {
        turned = small;
      } else {
        cv::warpAffine(small, turned, cv::Mat(cv::Matx23d((box_from_image * image_from_small).val)), box,
                       cv::INTER_LINEAR, cv::BORDER_REFLECT_101);
      }
      cv::copyMakeBorder(turned, full, 0, std::max(0, canvas.height - turned.rows), 0,
                         std::max(0, canvas.width - turned.cols), cv::BORDER_REFLECT_101);
      const cv::Matx33d image_from_box = box_from_image.inv();
      return map_of(full, cv::Matx23d(image_from_box.val), 8 / s, k % 2 == 0 ? 0.0 : 4 / s);
    };
    // The turned views one sqrt(2) step below the working size, the reduced
    // ones below that: every turn meets every scale change up to
    // sqrt(2)^search_scales either way.
    for (int k = 0; k < 8; ++k) views.turned.push_back(view(k, std::sqrt(2.0)));
    for (int k = 1; k <= options_.search_scales; ++k) views.reduced.push_back(view(0, std::pow(std::sqrt(2.0), k + 1)));
    return views;
  };
  if (image.name.empty()) return std::make_shared<const SearchViews>(make());
  std::ostringstream key;
  key << image.name << '\n' << image.pixels.cols << 'x' << image.pixels.rows << '\n' << matcher.Fingerprint();
  return search_views_.Get(key.str(), make);
}

AlignmentHypothesis PairAligner::SearchHypothesis(DenseMatcherInterface& matcher, const ImageView& a,
                                                  const ImageView& b) {
  const auto va = SearchViewsOf(matcher, a), vb = SearchViewsOf(matcher, b);
  ProfileScope scope("./search");
  AlignmentHypothesis best;
  best.source = "search";
  // Mutual nearest neighbours of `big`'s cells and each map of `small`'s,
  // then one similarity B -> A per map.
  const auto score = [&](const SearchMap& big, const std::vector<const SearchMap*>& small, bool big_is_a) {
    if (big.points.size() < 8) return;
    torch::Tensor lhs = big.descriptors;
    std::vector<torch::Tensor> parts;
    for (const SearchMap* m : small) parts.push_back(m->descriptors);
    torch::Tensor rhs = torch::cat(parts, 0);
    if (bfloat16_) lhs = lhs.to(torch::kBFloat16), rhs = rhs.to(torch::kBFloat16);
    const torch::Tensor sims = torch::mm(lhs, rhs.t()).to(torch::kFloat32);  // [rows, all small cells]
    int64_t offset = 0;
    for (const SearchMap* m : small) {
      const int64_t n = static_cast<int64_t>(m->points.size());
      if (n < 8) {
        offset += n;
        continue;
      }
      const torch::Tensor block = sims.slice(1, offset, offset + n);
      const torch::Tensor best_col = std::get<1>(block.max(1)).contiguous();  // per big row
      const torch::Tensor best_row = std::get<1>(block.max(0)).contiguous();  // per small cell
      const int64_t* bc = best_col.data_ptr<int64_t>();
      const int64_t* br = best_row.data_ptr<int64_t>();
      std::vector<cv::Point2f> pa, pb;
      for (int64_t c = 0; c < n; ++c) {
        const int64_t r = br[c];
        if (bc[r] != c) continue;
        const cv::Point2f& pbig = big.points[r];
        const cv::Point2f& psmall = m->points[c];
        pa.push_back(big_is_a ? pbig : psmall);
        pb.push_back(big_is_a ? psmall : pbig);
      }
      offset += n;
      if (static_cast<int>(pa.size()) < options_.search_min_inliers) continue;
      const double cell_a = big_is_a ? big.cell : m->cell;
      std::vector<uchar> inlier;
      const cv::Mat affine = cv::estimateAffinePartial2D(pb, pa, inlier, cv::RANSAC, 1.5 * cell_a, 2000, 0.999, 10);
      if (affine.empty()) continue;
      const int count = cv::countNonZero(inlier);
      if (count <= best.inliers) continue;
      best.inliers = count;
      best.a_from_b = cv::Matx33d(affine.at<double>(0, 0), affine.at<double>(0, 1), affine.at<double>(0, 2),
                                  affine.at<double>(1, 0), affine.at<double>(1, 1), affine.at<double>(1, 2), 0, 0, 1);
      cv::Point2d centre(0, 0);
      for (size_t k = 0; k < inlier.size(); ++k) {
        if (inlier[k]) centre += cv::Point2d(pb[k]);
      }
      best.centre_b = centre / count;
    }
  };
  std::vector<const SearchMap*> reduced_a, reduced_b;
  for (const SearchMap& m : va->reduced) reduced_a.push_back(&m);
  for (const SearchMap& m : vb->reduced) reduced_b.push_back(&m);
  for (int k = 0; k < 8; ++k) {
    // B's content smaller in A (A zoomed in: A reduced) against B turned; B
    // zoomed in against A turned; and the turn alone (not k = 0: the first pass).
    score(vb->turned[k], reduced_a, false);
    score(va->turned[k], reduced_b, true);
    if (k > 0) score(va->turned[k], {&vb->turned[0]}, true);
  }
  if (best.inliers < options_.search_min_inliers) best.inliers = 0;
  return best;
}

std::string PairAligner::Fingerprint() const {
  const AlignmentOptions& o = options_;
  if (!o.enabled) return "align=0";
  std::ostringstream out;
  out << "align=1 sup=" << o.min_support << "/" << o.support_max_error << " from_matches=" << o.from_matches
      << " feat=" << ChoiceName(AlignmentFeaturesChoices(), o.features) << "/" << o.max_features << "/"
      << o.feature_image_size << "/" << o.ratio << "/" << o.sift_contrast_threshold << "/root/" << o.cross_check
      << " seeds=" << o.min_seeds << "/" << o.seed_radius << "/" << o.seed_max_turn_spread << " grow=" << o.grow_rounds << "/" << o.grow_radius << " inl=" << o.min_inliers << " ransac=" << o.ransac_error
      << " hyp=" << o.max_hypotheses << " scale=" << o.max_scale << " change=" << o.min_scale_change << "/"
      << o.min_rotation_deg;
  if (o.search) out << " search=" << o.search_scales << "/" << o.search_min_inliers;
  return out.str();
}

AlignedPairResult AlignWeakPair(DenseMatcherInterface& matcher, PairAligner& aligner, const ImageView& a,
                                const ImageView& b, std::vector<Correspondence> matches,
                                const AnchorPoints& anchors_a, const AnchorPoints& anchors_b,
                                const RefinementImage& image_a, const RefinementImage& image_b,
                                const AnchorOptions& anchors, const RefinementOptions& first_pass_refinement) {
  AlignedPairResult r;
  // No give-up at the coarse level here: a seed predicted through a feature
  // match's similarity, or a look-up on a canvas of a large scale change,
  // may be 10 px off and still travelling there (matcher/refinement.h).
  RefinementOptions refinement = first_pass_refinement;
  refinement.coarse_give_up_ncc = 0;
  const AlignmentOptions& o = aligner.options();
  r.first_support = r.support = GeometricSupport(matches, o.support_max_error);
  r.matches = std::move(matches);
  if (r.first_support >= o.min_support) return r;
  r.weak = true;
  AnchorOptions scaled = anchors;
  scaled.scaled_snap = true;
  // A hypothesis matched on its canvas and looked up at the anchors; its
  // matches replace the kept ones (and whatever seeded them) when they have
  // more support.
  const auto try_hypothesis = [&](const AlignmentHypothesis& h) {
    const DenseMatch aligned = aligner.MatchAligned(matcher, a, b, h);
    AnchorMatchStats stats;
    auto found = MatchAnchors(aligned, anchors_a, anchors_b, image_a, image_b, scaled, refinement, &stats);
    const int support = GeometricSupport(found, o.support_max_error);
    if (support <= r.support) return;
    r.matches = std::move(found);
    r.stats = stats;
    r.support = support;
    r.aligned_by = h.source;
    r.aligned_inliers = h.inliers;
    r.seeded = r.grown = 0;
  };
  const FeaturePairs features = aligner.FeaturePairsOf(a, b);
  for (const AlignmentHypothesis& h : aligner.Hypotheses(a, b, r.matches, features)) try_hypothesis(h);
  // Still weak: the anchors around the feature seeds, united with the kept matches (an anchor of
  // either image in one match only, the kept ones first).
  const auto seed = [&] {
    const FeaturePairs seeds = SeedsOf(features, o.support_max_error, o.min_seeds, o.seed_max_turn_spread);
    r.seeds = static_cast<int>(seeds.size());
    if (seeds.size() == 0) return;
    std::vector<Correspondence> united = r.matches;
    {
      ProfileScope scope("./seeds");
      AddUnused(SeededMatch(seeds, a.pixels.size(), b.pixels.size(), o.seed_radius), anchors_a, anchors_b, image_a,
                image_b, scaled, refinement, &united);
    }
    {  // which seeds produced the added matches (the nearest seed in A)
      std::vector<char> productive(seeds.size(), 0);
      for (size_t k = r.matches.size(); k < united.size(); ++k) {
        size_t best = 0;
        double best_d = 1e30;
        for (size_t s = 0; s < seeds.size(); ++s) {
          const double d = std::hypot(FromColmapPixel(united[k].x1) - seeds.a[s].x, FromColmapPixel(united[k].y1) - seeds.a[s].y);
          if (d < best_d) best_d = d, best = s;
        }
        productive[best] = 1;
      }
      r.productive_seeds = static_cast<int>(std::count(productive.begin(), productive.end(), 1));
    }
    // Grown: the anchors around the pair's matches, predicted by the local affine maps of their
    // neighbours, in rounds while they add matches.
    const size_t seeded = united.size();
    for (int round = 0; round < o.grow_rounds && united.size() > r.matches.size(); ++round) {
      ProfileScope scope("./growth");
      if (AddUnused(GrownMatch(united, a.pixels.size(), b.pixels.size(), o.grow_radius, 3 * o.grow_radius, 4), anchors_a,
                    anchors_b, image_a, image_b, scaled, refinement, &united) == 0) {
        break;
      }
    }
    const int support = GeometricSupport(united, o.support_max_error);
    if (support <= r.support) return;
    r.seeded = static_cast<int>(united.size() - r.matches.size());
    r.grown = static_cast<int>(united.size() - seeded);
    r.matches = std::move(united);
    r.support = support;
    r.aligned_by = r.aligned_by.empty() ? "seeds" : r.aligned_by + " + seeds";
  };
  if (r.support < o.min_support && o.min_seeds > 0) seed();
  // Still weak: the coarse search over turns and scales, its hypothesis matched as the others are.
  if (r.support < o.min_support && o.search && matcher.MatchesAnyImage()) {
    r.searched = true;
    AlignmentHypothesis h = aligner.SearchHypothesis(matcher, a, b);
    r.search_inliers = h.inliers;
    if (h.inliers > 0 && aligner.Gate(a.pixels.size(), b.pixels.size(), &h)) try_hypothesis(h);
  }
  return r;
}

}  // namespace rgm
