#include "matcher/refinement.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "util/image_io.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

inline bool Inside(const cv::Mat& im, float x, float y) {
  return x >= 0 && y >= 0 && x <= im.cols - 1 && y <= im.rows - 1;
}

// Coordinates of a network pixel at pyramid level l (each level halves).
inline float ToLevel(float v, int l) { return (v + 0.5f) / static_cast<float>(1 << l) - 0.5f; }
inline float FromLevel(float v, int l) { return (v + 0.5f) * static_cast<float>(1 << l) - 0.5f; }

// Scratch buffers of one thread.
struct Workspace {
  std::vector<float> t;       // template, [n]
  std::vector<float> gx, gy;  // J^-T grad T, [n]
  std::vector<float> wide;    // template with a 1-px border, [(side+2)^2]
};

// Lucas-Kanade of one point at one level: q (level coordinates) updated in
// place. Returns false when the window is ill-conditioned, flat or leaves B.
bool SolveLevel(const cv::Mat& a, const cv::Mat& b, float px, float py, float* qx, float* qy, const cv::Matx22f& jac,
                const cv::Matx22f& jac_inv_t, const RefinementOptions& o, bool check_conditioning, float* ncc,
                Workspace* ws) {
  const int half = o.window / 2, side = 2 * half + 1, wide = side + 2;
  const int n = side * side;
  ws->t.resize(n);
  ws->gx.resize(n);
  ws->gy.resize(n);
  ws->wide.resize(wide * wide);
  // Template with a border for central differences.
  const bool template_inside = px - half - 1 >= 0 && py - half - 1 >= 0 && px + half + 1 < a.cols - 1 &&
                               py + half + 1 < a.rows - 1;
  for (int v = 0; v < wide; ++v) {
    for (int u = 0; u < wide; ++u) {
      const float x = px + (u - half - 1), y = py + (v - half - 1);
      ws->wide[v * wide + u] = template_inside ? SampleBilinearInside(a, x, y) : SampleBilinear<float>(a, x, y);
    }
  }
  double mean_t = 0;
  double h00 = 0, h01 = 0, h11 = 0;
  for (int v = 0; v < side; ++v) {
    for (int u = 0; u < side; ++u) {
      const int k = v * side + u, c = (v + 1) * wide + (u + 1);
      const float dx = 0.5f * (ws->wide[c + 1] - ws->wide[c - 1]);
      const float dy = 0.5f * (ws->wide[c + wide] - ws->wide[c - wide]);
      ws->t[k] = ws->wide[c];
      mean_t += ws->t[k];
      // Gradient of B in its own pixels: J^-T times the template's gradient.
      ws->gx[k] = jac_inv_t(0, 0) * dx + jac_inv_t(0, 1) * dy;
      ws->gy[k] = jac_inv_t(1, 0) * dx + jac_inv_t(1, 1) * dy;
      h00 += ws->gx[k] * ws->gx[k];
      h01 += ws->gx[k] * ws->gy[k];
      h11 += ws->gy[k] * ws->gy[k];
    }
  }
  mean_t /= n;
  // The template's sums that every iteration needs (t zero-mean from here).
  double var_t = 0, sum_t = 0, sum_gx = 0, sum_gy = 0, t_gx = 0, t_gy = 0;
  for (int k = 0; k < n; ++k) {
    ws->t[k] -= static_cast<float>(mean_t);
    var_t += ws->t[k] * ws->t[k];
    sum_t += ws->t[k];
    sum_gx += ws->gx[k];
    sum_gy += ws->gy[k];
    t_gx += ws->t[k] * ws->gx[k];
    t_gy += ws->t[k] * ws->gy[k];
  }
  const double det = h00 * h11 - h01 * h01;
  if (check_conditioning) {
    const double tr = 0.5 * (h00 + h11);
    const double min_eig = (tr - std::sqrt(std::max(0.0, tr * tr - det))) / n;
    if (min_eig < o.min_eigenvalue) return false;
  }
  if (det <= 1e-9 || var_t <= 1e-6 * n) return false;
  const double i00 = h11 / det, i01 = -h01 / det, i11 = h00 / det;
  const double std_t = std::sqrt(var_t / n);
  const float* t = ws->t.data();
  const float* gx = ws->gx.data();
  const float* gy = ws->gy.data();
  bool converged = false;
  for (int it = 0;; ++it) {
    if (!Inside(b, *qx, *qy)) return false;
    // B's window through the local affine map, in one pass: its sum, its
    // square, and its products with the template and its two gradients are
    // all the correlation and the Gauss-Newton step need. Where the window's
    // corners lie inside B (so all of it: it is convex), no sample is clamped.
    const float x_start = *qx - jac(0, 0) * half - jac(0, 1) * half, y_start = *qy - jac(1, 0) * half - jac(1, 1) * half;
    const float span = static_cast<float>(side - 1);
    bool inside = true;
    for (const float cu : {0.0f, span}) {
      for (const float cv : {0.0f, span}) {
        const float x = x_start + jac(0, 0) * cu + jac(0, 1) * cv, y = y_start + jac(1, 0) * cu + jac(1, 1) * cv;
        inside = inside && x >= 0 && y >= 0 && x < b.cols - 1 && y < b.rows - 1;
      }
    }
    double s_w = 0, s_ww = 0, s_wt = 0, s_wgx = 0, s_wgy = 0;
    for (int v = 0; v < side; ++v) {
      const float dv = static_cast<float>(v - half);
      float x = *qx - jac(0, 0) * half + jac(0, 1) * dv;
      float y = *qy - jac(1, 0) * half + jac(1, 1) * dv;
      const int row = v * side;
      for (int u = 0; u < side; ++u, x += jac(0, 0), y += jac(1, 0)) {
        const float s = inside ? SampleBilinearInside(b, x, y) : SampleBilinear<float>(b, x, y);
        const int k = row + u;
        s_w += s;
        s_ww += static_cast<double>(s) * s;
        s_wt += static_cast<double>(s) * t[k];
        s_wgx += static_cast<double>(s) * gx[k];
        s_wgy += static_cast<double>(s) * gy[k];
      }
    }
    const double mean_w = s_w / n;
    const double var_w = s_ww - s_w * mean_w;  // sum of (w - mean)^2
    if (var_w <= 1e-6 * n) return false;
    *ncc = static_cast<float>((s_wt - mean_w * sum_t) / std::sqrt(var_w * var_t));
    // The correlation is always that of the position returned.
    if (converged || it == o.max_iterations) break;
    // Residual r = alpha (w - mean) - t; the step solves H d = -sum g r.
    const double alpha = std_t / std::sqrt(var_w / n);
    const double b0 = alpha * (s_wgx - mean_w * sum_gx) - t_gx;
    const double b1 = alpha * (s_wgy - mean_w * sum_gy) - t_gy;
    const double dx = -(i00 * b0 + i01 * b1), dy = -(i01 * b0 + i11 * b1);
    *qx += static_cast<float>(dx);
    *qy += static_cast<float>(dy);
    converged = dx * dx + dy * dy < o.epsilon * o.epsilon;
  }
  return true;
}

// Coarse to fine for one point. Conditioning is checked at level 0.
RefinedPoint RefineOne(const RefinementImage& a, const RefinementImage& b, const cv::Point2f& p,
                       const cv::Point2f& q0, const cv::Matx22f& jac, int levels, const RefinementOptions& o,
                       Workspace* ws) {
  RefinedPoint out;
  const float det = jac(0, 0) * jac(1, 1) - jac(0, 1) * jac(1, 0);
  if (!(std::fabs(det) > 1e-3f) || !std::isfinite(det)) return out;
  const cv::Matx22f inv = jac.inv();
  const cv::Matx22f inv_t = inv.t();
  levels = std::min({levels, a.levels(), b.levels()});
  float qx = ToLevel(q0.x, levels - 1), qy = ToLevel(q0.y, levels - 1);
  float ncc = 0;
  for (int l = levels - 1; l >= 0; --l) {
    if (!SolveLevel(a.level(l), b.level(l), ToLevel(p.x, l), ToLevel(p.y, l), &qx, &qy, jac, inv_t, o, l == 0, &ncc,
                    ws)) {
      return out;
    }
    if (l > 0) {
      qx = ToLevel(FromLevel(qx, l), l - 1);
      qy = ToLevel(FromLevel(qy, l), l - 1);
    }
  }
  out.x = qx;
  out.y = qy;
  out.ncc = ncc;
  out.ok = std::isfinite(qx) && std::isfinite(qy);
  return out;
}

}  // namespace

void RefinementOptions::Check() const {
  CheckOption(window >= 3 && window % 2 == 1, "Refinement.window", window, "must be odd and at least 3");
  CheckOption(levels >= 1 && levels <= 6, "Refinement.levels", levels, "must be 1 to 6");
  CheckOption(max_iterations >= 1, "Refinement.max_iterations", max_iterations, "must be at least 1");
  CheckOption(max_fb_error > 0, "Refinement.max_fb_error", max_fb_error, "must be positive");
  CheckOption(min_ncc >= -1 && min_ncc <= 1, "Refinement.min_ncc", min_ncc, "must be in [-1, 1]");
  CheckOption(min_eigenvalue >= 0, "Refinement.min_eigenvalue", min_eigenvalue, "must not be negative");
  CheckOption(max_shift > 0, "Refinement.max_shift", max_shift, "must be positive");
  CheckOption(unrefined_score_factor > 0 && unrefined_score_factor <= 1, "Refinement.unrefined_score_factor",
              unrefined_score_factor, "must be in (0, 1]");
  CheckOption(image_cache_mb >= 0, "Refinement.image_cache_mb", image_cache_mb, "must not be negative");
  RGM_CHECK(epsilon > 0) << "RefinementOptions::epsilon must be positive";  // not a flag
}

RefinementImage::RefinementImage(const cv::Mat& pixels, int levels) {
  RGM_CHECK(levels >= 1) << "refinement needs at least one level";
  cv::Mat grey;
  cv::cvtColor(ToRgb8(pixels), grey, cv::COLOR_RGB2GRAY);
  cv::Mat f;
  grey.convertTo(f, CV_32F);
  pyramid_.push_back(f);
  for (int l = 1; l < levels && std::min(pyramid_.back().cols, pyramid_.back().rows) >= 32; ++l) {
    cv::Mat down;
    cv::pyrDown(pyramid_.back(), down);
    pyramid_.push_back(down);
  }
}

size_t RefinementImage::bytes() const {
  size_t total = 0;
  for (const cv::Mat& m : pyramid_) total += m.total() * m.elemSize();
  return total;
}

cv::Matx22f FlowJacobian(const cv::Mat& flow, float x, float y, float step) {
  return FlowJacobianAt([&](int ix, int iy) { return flow.at<cv::Vec2f>(iy, ix); }, flow.cols, flow.rows, x, y, step);
}

LocalAffineField::LocalAffineField(std::vector<std::pair<cv::Point2f, cv::Point2f>> pairs, double radius)
    : pairs_(std::move(pairs)), radius_(radius) {
  RGM_CHECK(radius > 0) << "radius must be positive";
  for (size_t n = 0; n < pairs_.size(); ++n) {
    grid_[Key(static_cast<int64_t>(std::floor(pairs_[n].first.x / radius_)),
              static_cast<int64_t>(std::floor(pairs_[n].first.y / radius_)))]
        .push_back(static_cast<int>(n));
  }
}

bool LocalAffineField::At(float x, float y, int min_neighbours, cv::Matx22f* jacobian) const {
  // Normal equations of [x y 1] -> x' and -> y', centred at (x, y).
  cv::Matx33d ata = cv::Matx33d::zeros();
  cv::Vec3d atx(0, 0, 0), aty(0, 0, 0);
  int count = 0;
  const int64_t cx = static_cast<int64_t>(std::floor(x / radius_)), cy = static_cast<int64_t>(std::floor(y / radius_));
  for (int64_t dy = -1; dy <= 1; ++dy) {
    for (int64_t dx = -1; dx <= 1; ++dx) {
      const auto it = grid_.find(Key(cx + dx, cy + dy));
      if (it == grid_.end()) continue;
      for (int m : it->second) {
        const cv::Point2f& a = pairs_[m].first;
        const double u = a.x - x, v = a.y - y;
        if (u * u + v * v > radius_ * radius_) continue;
        const cv::Vec3d row(u, v, 1);
        ata += row * row.t();
        atx += row * static_cast<double>(pairs_[m].second.x);
        aty += row * static_cast<double>(pairs_[m].second.y);
        ++count;
      }
    }
  }
  if (count < min_neighbours) return false;
  cv::Vec3d sx, sy;
  if (!cv::solve(ata, atx, sx, cv::DECOMP_SVD) || !cv::solve(ata, aty, sy, cv::DECOMP_SVD)) return false;
  *jacobian = cv::Matx22f(static_cast<float>(sx[0]), static_cast<float>(sx[1]), static_cast<float>(sy[0]),
                          static_cast<float>(sy[1]));
  const float det = (*jacobian)(0, 0) * (*jacobian)(1, 1) - (*jacobian)(0, 1) * (*jacobian)(1, 0);
  return std::isfinite(det) && det > 0.05f && det < 20.0f;
}

std::vector<RefinedPoint> RefinePoints(const RefinementImage& a, const RefinementImage& b,
                                       const std::vector<cv::Point2f>& p, const std::vector<cv::Point2f>& q0,
                                       const std::vector<cv::Matx22f>& jacobians, const RefinementOptions& o) {
  RGM_CHECK(p.size() == q0.size() && (jacobians.empty() || jacobians.size() == p.size())) << "refinement inputs differ in size";
  std::vector<RefinedPoint> out(p.size());
  const int64_t n = static_cast<int64_t>(p.size());
  const int64_t chunk = 256;
  cv::parallel_for_(cv::Range(0, static_cast<int>((n + chunk - 1) / chunk)), [&](const cv::Range& range) {
    Workspace ws;
    for (int c = range.start; c < range.end; ++c) {
      for (int64_t i = c * chunk; i < std::min(n, (c + 1) * chunk); ++i) {
        const cv::Matx22f jac = jacobians.empty() ? cv::Matx22f::eye() : jacobians[i];
        RefinedPoint r = RefineOne(a, b, p[i], q0[i], jac, o.levels, o, &ws);
        if (r.ok) {
          const float shift = std::hypot(r.x - q0[i].x, r.y - q0[i].y);
          r.ok = shift <= o.max_shift && r.ncc >= o.min_ncc;
        }
        if (r.ok) {
          // Backward: B's window at the refined point matched in A from p;
          // one level, since a consistent match starts at the answer.
          const RefinedPoint back = RefineOne(b, a, {r.x, r.y}, p[i], jac.inv(), 1, o, &ws);
          r.ok = back.ok && std::hypot(back.x - p[i].x, back.y - p[i].y) <= o.max_fb_error;
        }
        out[i] = r;
      }
    }
  });
  return out;
}

void RefinementStats::Add(const RefinementStats& o) {
  const int64_t total = refined + o.refined;
  mean_shift = total > 0 ? (mean_shift * refined + o.mean_shift * o.refined) / total : 0.0;
  input += o.input;
  refined += o.refined;
  unrefined += o.unrefined;
}

RefinementStats RefineCorrespondences(const RefinementImage& a, const RefinementImage& b, const cv::Mat& flow_ab,
                                      const RefinementOptions& o, std::vector<Correspondence>* matches) {
  RefinementStats stats;
  stats.input = static_cast<int64_t>(matches->size());
  std::vector<cv::Point2f> p, q0;
  std::vector<cv::Matx22f> jac;
  for (const Correspondence& c : *matches) {
    p.emplace_back(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
    q0.emplace_back(FromColmapPixel(c.x2), FromColmapPixel(c.y2));
    if (o.affine) jac.push_back(FlowJacobian(flow_ab, p.back().x, p.back().y, static_cast<float>(o.window / 2)));
  }
  const std::vector<RefinedPoint> refined = RefinePoints(a, b, p, q0, jac, o);
  std::vector<Correspondence> kept;
  kept.reserve(matches->size());
  double shift = 0;
  for (size_t i = 0; i < matches->size(); ++i) {
    Correspondence c = (*matches)[i];
    if (refined[i].ok) {
      shift += std::hypot(refined[i].x - q0[i].x, refined[i].y - q0[i].y);
      c.x2 = ToColmapPixel(refined[i].x);
      c.y2 = ToColmapPixel(refined[i].y);
      c.score *= std::max(refined[i].ncc, 1e-3f);
      ++stats.refined;
      kept.push_back(c);
    } else if (o.keep_unrefined) {
      c.score *= static_cast<float>(o.unrefined_score_factor);
      ++stats.unrefined;
      kept.push_back(c);
    }
  }
  stats.mean_shift = stats.refined > 0 ? shift / stats.refined : 0.0;
  *matches = std::move(kept);
  return stats;
}

}  // namespace rgm
