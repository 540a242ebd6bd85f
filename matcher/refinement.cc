#include "matcher/refinement.h"

#include <sstream>

#include <algorithm>
#include <cmath>
#include <atomic>
#include <opencv2/imgproc.hpp>
#include <ATen/Parallel.h>
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define RGM_REFINEMENT_AVX2 1
#endif

#include "network/simd.h"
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

// A window of A at one level, ready for Gauss-Newton: the zero-mean template
// and B's gradients through the local affine map (J^-T grad T), each [n + 8]
// (the last 8 zero: the vector path reads past a row's end), and the sums
// every iteration needs.
struct Template {
  std::vector<float> t, gx, gy;
  double sum_t = 0, sum_gx = 0, sum_gy = 0, t_gx = 0, t_gy = 0, var_t = 0, std_t = 0;
  double i00 = 0, i01 = 0, i11 = 0;  // the inverse of the Gauss-Newton matrix
};

// Scratch buffers of one thread.
struct Workspace {
  Template fine, coarse;      // level 0's template, and the current coarser level's
  std::vector<float> wide;    // template with a 1-px border, [(side+2)^2]
};

// The five sums of one Gauss-Newton iteration over B's window through the
// local affine map: the window's sum and square, and its products with the
// template and the template's two gradients. Sample (u, v) of the window lies
// at (x0 + u jac00 + v jac01, y0 + u jac10 + v jac11).
struct WindowSums {
  double w = 0, ww = 0, wt = 0, wgx = 0, wgy = 0;
};

std::atomic<bool> g_vector_sums{true};

// Scalar sums. kInside: the window lies wholly inside B (0 <= x < cols - 1,
// 0 <= y < rows - 1 at its corners, hence everywhere), so no sample needs
// clamping; otherwise every sample is clamped into B.
template <bool kInside>
WindowSums SumsScalar(const cv::Mat& b, float x0, float y0, const cv::Matx22f& jac, int side, const float* t,
                      const float* gx, const float* gy) {
  WindowSums s;
  for (int v = 0; v < side; ++v) {
    const float xr = x0 + jac(0, 1) * v, yr = y0 + jac(1, 1) * v;
    const int row = v * side;
    for (int u = 0; u < side; ++u) {
      const float x = xr + jac(0, 0) * u, y = yr + jac(1, 0) * u;
      const float w = kInside ? SampleBilinearInside(b, x, y) : SampleBilinear<float>(b, x, y);
      const int k = row + u;
      s.w += w;
      s.ww += static_cast<double>(w) * w;
      s.wt += static_cast<double>(w) * t[k];
      s.wgx += static_cast<double>(w) * gx[k];
      s.wgy += static_cast<double>(w) * gy[k];
    }
  }
  return s;
}

#ifdef RGM_REFINEMENT_AVX2
// SumsScalar<true>, eight samples at a time (AVX2 gathers and FMA). Each row's
// sums are taken in float and added to double accumulators, so the result
// differs from SumsScalar<true> by rounding only.
__attribute__((target("avx2,fma"))) inline __m256d AddHalves(__m256d acc, __m256 v) {
  return _mm256_add_pd(acc, _mm256_add_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(v)),
                                          _mm256_cvtps_pd(_mm256_extractf128_ps(v, 1))));
}

__attribute__((target("avx2,fma"))) inline double Total(__m256d v) {
  alignas(32) double lanes[4];
  _mm256_store_pd(lanes, v);
  return (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
}

__attribute__((target("avx2,fma"))) WindowSums SumsInsideAvx2(const cv::Mat& b, float x0, float y0,
                                                              const cv::Matx22f& jac, int side, const float* t,
                                                              const float* gx, const float* gy) {
  const float* base = b.ptr<float>(0);
  const int stride = static_cast<int>(b.step1());
  const __m256 lane = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256 j00 = _mm256_set1_ps(jac(0, 0)), j10 = _mm256_set1_ps(jac(1, 0));
  const __m256i vstride = _mm256_set1_epi32(stride);
  __m256d aw = _mm256_setzero_pd(), aww = aw, awt = aw, awgx = aw, awgy = aw;
  for (int v = 0; v < side; ++v) {
    const float xr = x0 + jac(0, 1) * v, yr = y0 + jac(1, 1) * v;
    const int row = v * side;
    __m256 rw = _mm256_setzero_ps(), rww = rw, rwt = rw, rwgx = rw, rwgy = rw;
    for (int u = 0; u < side; u += 8) {
      const __m256 us = _mm256_add_ps(_mm256_set1_ps(static_cast<float>(u)), lane);
      // Lanes past the row's end are masked: zero in the sums.
      const __m256i mask = _mm256_castps_si256(_mm256_cmp_ps(us, _mm256_set1_ps(static_cast<float>(side)), _CMP_LT_OQ));
      const __m256 x = _mm256_fmadd_ps(us, j00, _mm256_set1_ps(xr));
      const __m256 y = _mm256_fmadd_ps(us, j10, _mm256_set1_ps(yr));
      const __m256i ix = _mm256_cvttps_epi32(x), iy = _mm256_cvttps_epi32(y);
      const __m256 fx = _mm256_sub_ps(x, _mm256_cvtepi32_ps(ix)), fy = _mm256_sub_ps(y, _mm256_cvtepi32_ps(iy));
      // Masked lanes read pixel 0 (always there) and are zeroed below.
      const __m256i idx = _mm256_and_si256(_mm256_add_epi32(_mm256_mullo_epi32(iy, vstride), ix), mask);
      const __m256 maskf = _mm256_castsi256_ps(mask);
      // Each sample's two horizontal neighbours are adjacent: one 64-bit
      // gather element per row of the 2x2 cell, half the loads of four 32-bit
      // gathers. Samples 0 1 4 5 go in the first gather, 2 3 6 7 in the
      // second, so that the even / odd floats of the pair come out in order.
      const __m256i order = _mm256_permutevar8x32_epi32(idx, _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7));
      const __m128i first = _mm256_castsi256_si128(order), second = _mm256_extracti128_si256(order, 1);
      const auto* row0 = reinterpret_cast<const long long*>(base);
      const auto* row1 = reinterpret_cast<const long long*>(base + stride);
      const __m256 t0 = _mm256_castsi256_ps(_mm256_i32gather_epi64(row0, first, 4));
      const __m256 t1 = _mm256_castsi256_ps(_mm256_i32gather_epi64(row0, second, 4));
      const __m256 b0 = _mm256_castsi256_ps(_mm256_i32gather_epi64(row1, first, 4));
      const __m256 b1 = _mm256_castsi256_ps(_mm256_i32gather_epi64(row1, second, 4));
      const __m256 p00 = _mm256_shuffle_ps(t0, t1, _MM_SHUFFLE(2, 0, 2, 0));
      const __m256 p01 = _mm256_shuffle_ps(t0, t1, _MM_SHUFFLE(3, 1, 3, 1));
      const __m256 p10 = _mm256_shuffle_ps(b0, b1, _MM_SHUFFLE(2, 0, 2, 0));
      const __m256 p11 = _mm256_shuffle_ps(b0, b1, _MM_SHUFFLE(3, 1, 3, 1));
      const __m256 top = _mm256_fmadd_ps(fx, _mm256_sub_ps(p01, p00), p00);
      const __m256 bottom = _mm256_fmadd_ps(fx, _mm256_sub_ps(p11, p10), p10);
      const __m256 w = _mm256_and_ps(_mm256_fmadd_ps(fy, _mm256_sub_ps(bottom, top), top), maskf);
      const int k = row + u;
      rw = _mm256_add_ps(rw, w);
      rww = _mm256_fmadd_ps(w, w, rww);
      rwt = _mm256_fmadd_ps(w, _mm256_loadu_ps(t + k), rwt);
      rwgx = _mm256_fmadd_ps(w, _mm256_loadu_ps(gx + k), rwgx);
      rwgy = _mm256_fmadd_ps(w, _mm256_loadu_ps(gy + k), rwgy);
    }
    aw = AddHalves(aw, rw);
    aww = AddHalves(aww, rww);
    awt = AddHalves(awt, rwt);
    awgx = AddHalves(awgx, rwgx);
    awgy = AddHalves(awgy, rwgy);
  }
  WindowSums s;
  s.w = Total(aw);
  s.ww = Total(aww);
  s.wt = Total(awt);
  s.wgx = Total(awgx);
  s.wgy = Total(awgy);
  return s;
}

#endif

// A's window at (px, py) of one level as a Template. False when it cannot
// steer a match: flat, or (check_conditioning) its structure tensor's
// smallest eigenvalue is under --Refinement.min_eigenvalue.
bool BuildTemplate(const cv::Mat& a, float px, float py, const cv::Matx22f& jac_inv_t, const RefinementOptions& o,
                   bool check_conditioning, Template* tp, std::vector<float>* wide_buffer) {
  const int half = o.window / 2, side = 2 * half + 1, wide = side + 2;
  const int n = side * side;
  tp->t.assign(n + 8, 0.0f);
  tp->gx.assign(n + 8, 0.0f);
  tp->gy.assign(n + 8, 0.0f);
  wide_buffer->resize(wide * wide);
  float* border = wide_buffer->data();
  // Template with a border for central differences.
  const bool template_inside = px - half - 1 >= 0 && py - half - 1 >= 0 && px + half + 1 < a.cols - 1 &&
                               py + half + 1 < a.rows - 1;
  if (template_inside) {
    // Whole-pixel offsets from p: one pair of bilinear weights for the whole
    // window, rows read in order (the compiler vectorises this).
    const int ix = static_cast<int>(std::floor(px)), iy = static_cast<int>(std::floor(py));
    const float fx = px - static_cast<float>(ix), fy = py - static_cast<float>(iy);
    for (int v = 0; v < wide; ++v) {
      const float* r0 = a.ptr<float>(iy + v - half - 1) + (ix - half - 1);
      const float* r1 = a.ptr<float>(iy + v - half) + (ix - half - 1);
      float* out = border + v * wide;
      for (int u = 0; u < wide; ++u) {
        out[u] = (1 - fy) * ((1 - fx) * r0[u] + fx * r0[u + 1]) + fy * ((1 - fx) * r1[u] + fx * r1[u + 1]);
      }
    }
  } else {
    for (int v = 0; v < wide; ++v) {
      for (int u = 0; u < wide; ++u) {
        const float x = px + (u - half - 1), y = py + (v - half - 1);
        border[v * wide + u] = SampleBilinear<float>(a, x, y);
      }
    }
  }
  float* t = tp->t.data();
  float* gx = tp->gx.data();
  float* gy = tp->gy.data();
  double mean_t = 0;
  double h00 = 0, h01 = 0, h11 = 0;
  for (int v = 0; v < side; ++v) {
    for (int u = 0; u < side; ++u) {
      const int k = v * side + u, c = (v + 1) * wide + (u + 1);
      const float dx = 0.5f * (border[c + 1] - border[c - 1]);
      const float dy = 0.5f * (border[c + wide] - border[c - wide]);
      t[k] = border[c];
      mean_t += t[k];
      // Gradient of B in its own pixels: J^-T times the template's gradient.
      gx[k] = jac_inv_t(0, 0) * dx + jac_inv_t(0, 1) * dy;
      gy[k] = jac_inv_t(1, 0) * dx + jac_inv_t(1, 1) * dy;
      h00 += gx[k] * gx[k];
      h01 += gx[k] * gy[k];
      h11 += gy[k] * gy[k];
    }
  }
  mean_t /= n;
  // The template's sums that every iteration needs (t zero-mean from here).
  double var_t = 0, sum_t = 0, sum_gx = 0, sum_gy = 0, t_gx = 0, t_gy = 0;
  for (int k = 0; k < n; ++k) {
    t[k] -= static_cast<float>(mean_t);
    var_t += t[k] * t[k];
    sum_t += t[k];
    sum_gx += gx[k];
    sum_gy += gy[k];
    t_gx += t[k] * gx[k];
    t_gy += t[k] * gy[k];
  }
  const double det = h00 * h11 - h01 * h01;
  if (check_conditioning) {
    const double tr = 0.5 * (h00 + h11);
    const double min_eig = (tr - std::sqrt(std::max(0.0, tr * tr - det))) / n;
    if (min_eig < o.min_eigenvalue) return false;
  }
  if (det <= 1e-9 || var_t <= 1e-6 * n) return false;
  tp->sum_t = sum_t;
  tp->sum_gx = sum_gx;
  tp->sum_gy = sum_gy;
  tp->t_gx = t_gx;
  tp->t_gy = t_gy;
  tp->var_t = var_t;
  tp->std_t = std::sqrt(var_t / n);
  tp->i00 = h11 / det;
  tp->i01 = -h01 / det;
  tp->i11 = h00 / det;
  return true;
}

// Lucas-Kanade of one point at one level against its template: q (level
// coordinates) updated in place, the correlation of the position returned in
// *ncc. A point whose correlation after give_up_after updates is still under
// give_up_ncc (level 0, final) or coarse_give_up_ncc (the coarser levels)
// stops and fails: it would almost never reach min_ncc. Returns false when
// the window is flat or leaves B.
bool SolveLevel(const cv::Mat& b, const Template& tp, float* qx, float* qy, const cv::Matx22f& jac, bool final,
                const RefinementOptions& o, float* ncc) {
  const int half = o.window / 2, side = 2 * half + 1;
  const int n = side * side;
  const float* t = tp.t.data();
  const float* gx = tp.gx.data();
  const float* gy = tp.gy.data();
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
    WindowSums sums;
#ifdef RGM_REFINEMENT_AVX2
    if (inside && simd::HasAvx2Fma() && g_vector_sums.load(std::memory_order_relaxed)) {
      sums = SumsInsideAvx2(b, x_start, y_start, jac, side, t, gx, gy);
    } else
#endif
    {
      sums = inside ? SumsScalar<true>(b, x_start, y_start, jac, side, t, gx, gy)
                    : SumsScalar<false>(b, x_start, y_start, jac, side, t, gx, gy);
    }
    const double s_w = sums.w, s_ww = sums.ww, s_wt = sums.wt, s_wgx = sums.wgx, s_wgy = sums.wgy;
    const double mean_w = s_w / n;
    const double var_w = s_ww - s_w * mean_w;  // sum of (w - mean)^2
    if (var_w <= 1e-6 * n) return false;
    *ncc = static_cast<float>((s_wt - mean_w * tp.sum_t) / std::sqrt(var_w * tp.var_t));
    // The correlation is always that of the position returned.
    if (converged || it == o.max_iterations) break;
    if (it == o.give_up_after && *ncc < (final ? o.give_up_ncc : o.coarse_give_up_ncc)) return false;
    // Residual r = alpha (w - mean) - t; the step solves H d = -sum g r.
    const double alpha = tp.std_t / std::sqrt(var_w / n);
    const double b0 = alpha * (s_wgx - mean_w * tp.sum_gx) - tp.t_gx;
    const double b1 = alpha * (s_wgy - mean_w * tp.sum_gy) - tp.t_gy;
    const double dx = -(tp.i00 * b0 + tp.i01 * b1), dy = -(tp.i01 * b0 + tp.i11 * b1);
    *qx += static_cast<float>(dx);
    *qy += static_cast<float>(dy);
    converged = dx * dx + dy * dy < o.epsilon * o.epsilon;
  }
  return true;
}

// Coarse to fine for one point. Level 0's template is built (and its
// conditioning checked) first: a point that cannot be refined there costs no
// coarser iterations.
RefinedPoint RefineOne(const RefinementImage& a, const RefinementImage& b, const cv::Point2f& p,
                       const cv::Point2f& q0, const cv::Matx22f& jac, int levels, const RefinementOptions& o,
                       Workspace* ws) {
  RefinedPoint out;
  const float det = jac(0, 0) * jac(1, 1) - jac(0, 1) * jac(1, 0);
  if (!(std::fabs(det) > 1e-3f) || !std::isfinite(det)) return out;
  const cv::Matx22f inv = jac.inv();
  const cv::Matx22f inv_t = inv.t();
  if (!BuildTemplate(a.level(0), p.x, p.y, inv_t, o, true, &ws->fine, &ws->wide)) return out;
  levels = std::min({levels, a.levels(), b.levels()});
  float qx = ToLevel(q0.x, levels - 1), qy = ToLevel(q0.y, levels - 1);
  float ncc = 0;
  for (int l = levels - 1; l >= 0; --l) {
    if (l > 0) {
      if (!BuildTemplate(a.level(l), ToLevel(p.x, l), ToLevel(p.y, l), inv_t, o, false, &ws->coarse, &ws->wide) ||
          !SolveLevel(b.level(l), ws->coarse, &qx, &qy, jac, false, o, &ncc)) {
        return out;
      }
      qx = ToLevel(FromLevel(qx, l), l - 1);
      qy = ToLevel(FromLevel(qy, l), l - 1);
    } else if (!SolveLevel(b.level(0), ws->fine, &qx, &qy, jac, true, o, &ncc)) {
      return out;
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
  // Not flags.
  RGM_CHECK(epsilon > 0) << "RefinementOptions::epsilon must be positive";
  RGM_CHECK(give_up_after >= 0) << "RefinementOptions::give_up_after must not be negative";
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


std::vector<RefinedPoint> RefinePoints(const RefinementImage& a, const RefinementImage& b,
                                       const std::vector<cv::Point2f>& p, const std::vector<cv::Point2f>& q0,
                                       const std::vector<cv::Matx22f>& jacobians, const RefinementOptions& o) {
  RGM_CHECK(p.size() == q0.size() && (jacobians.empty() || jacobians.size() == p.size())) << "refinement inputs differ in size";
  std::vector<RefinedPoint> out(p.size());
  const int64_t n = static_cast<int64_t>(p.size());
  // LibTorch's threads (not OpenCV's pool: its workers would share the cores
  // with LibTorch's, still spinning after the network), chunks handed out in
  // turn since points differ in cost.
  const int64_t chunk = 256, chunks = (n + chunk - 1) / chunk;
  std::atomic<int64_t> next{0};
  at::parallel_for(0, std::min<int64_t>(at::get_num_threads(), chunks), 1, [&](int64_t, int64_t) {
    Workspace ws;
    for (int64_t c; (c = next.fetch_add(1)) < chunks;) {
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

void SetVectorRefinement(bool enabled) { g_vector_sums.store(enabled); }

bool VectorRefinementAvailable() {
#ifdef RGM_REFINEMENT_AVX2
  return simd::HasAvx2Fma();
#else
  return false;
#endif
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

std::string RefinementOptions::Fingerprint() const {
  if (!enabled) return "refine=0";
  std::ostringstream out;
  out << "refine=1 win=" << window << " lev=" << levels << " it=" << max_iterations << " eps=" << epsilon
      << " aff=" << affine << " fb=" << max_fb_error << " ncc=" << min_ncc << " eig=" << min_eigenvalue
      << " shift=" << max_shift << " keep=" << keep_unrefined << "/" << unrefined_score_factor;
  // The give-ups, where they can happen. The coarse one also keeps the
  // caches of builds without it apart: they looked both directions up in full.
  if (give_up_after <= max_iterations) {
    out << " giveup=" << give_up_after << "/" << give_up_ncc << "/" << coarse_give_up_ncc;
  }
  return out.str();
}

}  // namespace rgm
