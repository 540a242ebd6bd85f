#include "network/corr_kernels.h"

#include "network/simd.h"

#include <ATen/Parallel.h>
#include <immintrin.h>
#include <limits>
#include <vector>
#include <array>
#include <cmath>
#include <cstring>
#include <algorithm>
#include <map>


namespace rgm {
namespace {

// Bilinear lookup of a (2r+1)^2 window in one correlation map per query:
// map [N, h, w], centre [N, 2] (x, y) -> [N, (2r+1)^2], ordered (dy, dx)
// row-major, zero outside the map (grid_sample's zeros padding).
//
// Each query's (2r+2)^2 cell corners are first copied (as float, zero where
// they fall outside the map) into a patch whose rows are padded past a
// multiple of 8 floats, then interpolated separably: along x within each row, then
// along y between rows, as a + t (b - a). With AVX2 both passes run eight
// columns at a time with FMA, the same arithmetic for a query inside the map
// as for one at its border.
template <typename T>
inline void CopyPatchRow(const T* row, int64_t x0, int64_t w, int64_t count, float* out) {
  for (int64_t i = 0; i < count; ++i) {
    const int64_t x = x0 + i;
    out[i] = (x >= 0 && x < w) ? static_cast<float>(row[x]) : 0.f;
  }
}

// Eight columns of one patch row interpolated along x: a + t (b - a).
__attribute__((target("avx2,fma"))) inline __m256 AlongX(const float* row, __m256 tx) {
  const __m256 a = _mm256_loadu_ps(row), b = _mm256_loadu_ps(row + 1);
  return _mm256_fmadd_ps(tx, _mm256_sub_ps(b, a), a);
}

// `count` map values from a row, as float (bfloat16 widened eight at a time with AVX2).
inline void CopyInside(const float* row, int64_t count, bool, float* out) { std::memcpy(out, row, sizeof(float) * count); }
__attribute__((target("avx2,fma"))) inline void WidenAvx2(const c10::BFloat16* row, int64_t count, float* out) {
  int64_t i = 0;
  for (; i + 8 <= count; i += 8) _mm256_storeu_ps(out + i, simd::Load8(row + i));
  for (; i < count; ++i) out[i] = static_cast<float>(row[i]);
}
inline void CopyInside(const c10::BFloat16* row, int64_t count, bool avx2, float* out) {
  if (avx2) return WidenAvx2(row, count, out);
  for (int64_t i = 0; i < count; ++i) out[i] = static_cast<float>(row[i]);
}

__attribute__((target("avx2,fma"))) void InterpolatePatchAvx2(const float* v, int64_t stride, int64_t side,
                                                               float ax, float ay, float* o) {
  // v: side + 1 rows of `stride` floats (at least side + 9); o: side x side.
  const __m256 tx = _mm256_set1_ps(ax), ty = _mm256_set1_ps(ay);
  for (int64_t c = 0; c < side; c += 8) {
    __m256 upper = AlongX(v + c, tx);
    for (int64_t j = 0; j < side; ++j) {
      const __m256 lower = AlongX(v + (j + 1) * stride + c, tx);
      const __m256 value = _mm256_fmadd_ps(ty, _mm256_sub_ps(lower, upper), upper);
      if (c + 8 <= side) {
        _mm256_storeu_ps(o + j * side + c, value);
      } else {
        alignas(32) float last[8];
        _mm256_store_ps(last, value);
        std::memcpy(o + j * side + c, last, sizeof(float) * (side - c));
      }
      upper = lower;
    }
  }
}

void InterpolatePatchScalar(const float* v, int64_t stride, int64_t side, float ax, float ay, float* o) {
  for (int64_t j = 0; j < side; ++j) {
    const float* r0 = v + j * stride;
    const float* r1 = r0 + stride;
    for (int64_t i = 0; i < side; ++i) {
      const float upper = r0[i] + ax * (r0[i + 1] - r0[i]), lower = r1[i] + ax * (r1[i + 1] - r1[i]);
      o[j * side + i] = upper + ay * (lower - upper);
    }
  }
}

template <typename T>
void WindowLookupForward(const T* pm, const float* pc, float* po, int64_t n, int64_t h, int64_t w, int64_t r) {
  const int64_t side = 2 * r + 1, corners = side + 1;
  // Padded so that the vector pass's last block of a row (it reads columns
  // c to c + 8 for c < side) stays inside the row.
  const int64_t stride = (corners + 7) / 8 * 8 + 8;
  const bool avx2 = simd::HasAvx2Fma();
  at::parallel_for(0, n, 256, [&](int64_t begin, int64_t end) {
    std::vector<float> v(corners * stride, 0.f);
    for (int64_t q = begin; q < end; ++q) {
      const float cx = pc[2 * q], cy = pc[2 * q + 1];
      const float fx = std::floor(cx), fy = std::floor(cy);
      const float ax = cx - fx, ay = cy - fy;
      const int64_t x0 = static_cast<int64_t>(fx) - r, y0 = static_cast<int64_t>(fy) - r;
      const T* map = pm + q * h * w;
      const bool inside_x = x0 >= 0 && x0 + corners <= w;
      for (int64_t j = 0; j < corners; ++j) {
        const int64_t y = y0 + j;
        float* out = v.data() + j * stride;
        if (y < 0 || y >= h) {
          std::fill(out, out + corners, 0.f);
        } else if (inside_x) {
          CopyInside(map + y * w + x0, corners, avx2, out);
        } else {
          CopyPatchRow(map + y * w, x0, w, corners, out);
        }
      }
      float* o = po + q * side * side;
      if (avx2) {
        InterpolatePatchAvx2(v.data(), stride, side, ax, ay, o);
      } else {
        InterpolatePatchScalar(v.data(), stride, side, ax, ay, o);
      }
    }
  });
}

class WindowLookupFunction : public torch::autograd::Function<WindowLookupFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& map,
                               const torch::Tensor& centre, int64_t radius) {
    auto m = map.contiguous();
    auto c = centre.detach().contiguous();
    const int64_t n = m.size(0), h = m.size(1), w = m.size(2), side = 2 * radius + 1;
    auto out = torch::empty({n, side * side}, m.options().dtype(torch::kFloat));
    if (m.scalar_type() == torch::kBFloat16) {
      TORCH_CHECK(!torch::GradMode::is_enabled(), "WindowLookupCpu: bfloat16 maps are for inference");
      WindowLookupForward(m.data_ptr<at::BFloat16>(), c.data_ptr<float>(), out.data_ptr<float>(), n, h, w, radius);
    } else {
      WindowLookupForward(m.data_ptr<float>(), c.data_ptr<float>(), out.data_ptr<float>(), n, h, w, radius);
    }
    ctx->save_for_backward({c});
    ctx->saved_data["radius"] = radius;
    ctx->saved_data["h"] = h;
    ctx->saved_data["w"] = w;
    return out;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grads) {
    auto c = ctx->get_saved_variables()[0];
    const int64_t r = ctx->saved_data["radius"].toInt(), h = ctx->saved_data["h"].toInt(),
                  w = ctx->saved_data["w"].toInt(), side = 2 * r + 1;
    auto g = grads[0].contiguous();
    const int64_t n = g.size(0);
    auto gm = torch::zeros({n, h, w}, g.options());
    const float* pg = g.data_ptr<float>();
    const float* pc = c.data_ptr<float>();
    float* pm = gm.data_ptr<float>();
    // Every query owns its map: no two tasks write the same element.
    at::parallel_for(0, n, 256, [&](int64_t begin, int64_t end) {
      for (int64_t q = begin; q < end; ++q) {
        const float cx = pc[2 * q], cy = pc[2 * q + 1];
        const float fx = std::floor(cx), fy = std::floor(cy);
        const float ax = cx - fx, ay = cy - fy;
        const int64_t x0 = static_cast<int64_t>(fx) - r, y0 = static_cast<int64_t>(fy) - r;
        const float wts[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
        float* row = pm + q * h * w;
        const float* gq = pg + q * side * side;
        for (int64_t j = 0; j < side; ++j) {
          for (int64_t i = 0; i < side; ++i) {
            const float gv = gq[j * side + i];
            if (gv == 0.f) continue;
            for (int k = 0; k < 4; ++k) {
              const int64_t x = x0 + i + (k & 1), y = y0 + j + (k >> 1);
              if (x >= 0 && y >= 0 && x < w && y < h) row[y * w + x] += gv * wts[k];
            }
          }
        }
      }
    });
    return {gm, torch::Tensor(), torch::Tensor()};
  }
};

// Relative integer positions (dx, dy) in [-r, r+1]^2 touched by the bilinear
// corners of the L1-ball offsets, and for every offset the indices of its four
// corners in that list.
struct BallCorners {
  std::vector<int> dx, dy;             // needed integer positions
  std::vector<std::array<int, 4>> at;  // per offset: (0,0), (1,0), (0,1), (1,1)
};

const BallCorners& CornersOf(int radius) {
  static thread_local std::map<int, BallCorners> cache;
  auto it = cache.find(radius);
  if (it != cache.end()) return it->second;
  BallCorners c;
  const int side = 2 * radius + 2;
  std::vector<int> index(side * side, -1);
  auto id = [&](int x, int y) {
    int& slot = index[(y + radius) * side + (x + radius)];
    if (slot < 0) {
      slot = static_cast<int>(c.dx.size());
      c.dx.push_back(x);
      c.dy.push_back(y);
    }
    return slot;
  };
  for (int oy = -radius; oy <= radius; ++oy) {
    for (int ox = -radius; ox <= radius; ++ox) {
      if (std::abs(ox) + std::abs(oy) > radius) continue;
      c.at.push_back({id(ox, oy), id(ox + 1, oy), id(ox, oy + 1), id(ox + 1, oy + 1)});
    }
  }
  return cache.emplace(radius, std::move(c)).first->second;
}

// What both local-correlation kernels read: fr, ft [B, H, W, C] contiguous,
// coords [B, 2, H, W], the ball's corners; and where a pixel's target lies.
struct LocalCorrInputs {
  LocalCorrInputs(const torch::Tensor& fr, const torch::Tensor& ft, const torch::Tensor& coords, int radius)
      : b(fr.size(0)), h(fr.size(1)), w(fr.size(2)), c(fr.size(3)), bc(CornersOf(radius)),
        k(static_cast<int64_t>(bc.at.size())), np(static_cast<int64_t>(bc.dx.size())),
        scale(1.0f / std::sqrt(static_cast<float>(c))), pr(fr.data_ptr<float>()), pt(ft.data_ptr<float>()),
        pc(coords.data_ptr<float>()) {}
  // The target of pixel (x, y) of item bi: its integer corner and bilinear weights.
  struct Position {
    int64_t x0, y0;
    float w00, w10, w01, w11;
  };
  Position At(int64_t bi, int64_t y, int64_t x) const {
    const float cx = pc[((bi * 2 + 0) * h + y) * w + x], cy = pc[((bi * 2 + 1) * h + y) * w + x];
    const float fx = std::floor(cx), fy = std::floor(cy);
    const float ax = cx - fx, ay = cy - fy;
    return {static_cast<int64_t>(fx), static_cast<int64_t>(fy), (1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay,
            ax * ay};
  }
  int64_t b, h, w, c;
  const BallCorners& bc;
  int64_t k, np;
  float scale;
  const float *pr, *pt, *pc;
};

// fr, ft: [B, H, W, C] contiguous; coords: [B, 2, H, W]; out: [B, K, H, W].
void LocalCorrForwardCpu(const torch::Tensor& fr, const torch::Tensor& ft, const torch::Tensor& coords, int radius,
                         torch::Tensor& out) {
  const LocalCorrInputs in(fr, ft, coords, radius);
  const int64_t b = in.b, h = in.h, w = in.w, c = in.c, k = in.k, np = in.np;
  const BallCorners& bc = in.bc;
  const float scale = in.scale, *pr = in.pr, *pt = in.pt;
  float* po = out.data_ptr<float>();
  at::parallel_for(0, b * h, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> dots(np);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t bi = row / h, y = row % h;
      for (int64_t x = 0; x < w; ++x) {
        const LocalCorrInputs::Position q = in.At(bi, y, x);
        const int64_t x0 = q.x0, y0 = q.y0;
        const float* ref = pr + ((bi * h + y) * w + x) * c;
        for (int64_t p = 0; p < np; ++p) {
          const int64_t tx = x0 + bc.dx[p], ty = y0 + bc.dy[p];
          dots[p] = (tx >= 0 && ty >= 0 && tx < w && ty < h) ? Dot(ref, pt + ((bi * h + ty) * w + tx) * c, c) : 0.f;
        }
        const float w00 = q.w00, w10 = q.w10, w01 = q.w01, w11 = q.w11;
        for (int64_t i = 0; i < k; ++i) {
          const auto& a = bc.at[i];
          po[((bi * k + i) * h + y) * w + x] =
              scale * (w00 * dots[a[0]] + w10 * dots[a[1]] + w01 * dots[a[2]] + w11 * dots[a[3]]);
        }
      }
    }
  });
}

// Gradients of the above with respect to fr and ft (channel-last).
void LocalCorrBackwardCpu(const torch::Tensor& fr, const torch::Tensor& ft, const torch::Tensor& coords, int radius,
                          const torch::Tensor& grad, torch::Tensor& gr, torch::Tensor& gt) {
  const LocalCorrInputs in(fr, ft, coords, radius);
  const int64_t b = in.b, h = in.h, w = in.w, c = in.c, k = in.k, np = in.np;
  const BallCorners& bc = in.bc;
  const float scale = in.scale, *pr = in.pr, *pt = in.pt;
  const float* pg = grad.data_ptr<float>();
  float* pgr = gr.data_ptr<float>();
  float* pgt = gt.data_ptr<float>();
  // One batch item per task: the target gradients of different items never overlap.
  at::parallel_for(0, b, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> g(np);
    for (int64_t bi = begin; bi < end; ++bi) {
      for (int64_t y = 0; y < h; ++y) {
        for (int64_t x = 0; x < w; ++x) {
          const LocalCorrInputs::Position q = in.At(bi, y, x);
          const int64_t x0 = q.x0, y0 = q.y0;
          const float w00 = q.w00, w10 = q.w10, w01 = q.w01, w11 = q.w11;
          std::fill(g.begin(), g.end(), 0.f);
          for (int64_t i = 0; i < k; ++i) {
            const float gi = scale * pg[((bi * k + i) * h + y) * w + x];
            const auto& a = bc.at[i];
            g[a[0]] += gi * w00;
            g[a[1]] += gi * w10;
            g[a[2]] += gi * w01;
            g[a[3]] += gi * w11;
          }
          const float* ref = pr + ((bi * h + y) * w + x) * c;
          float* gref = pgr + ((bi * h + y) * w + x) * c;
          for (int64_t p = 0; p < np; ++p) {
            const int64_t tx = x0 + bc.dx[p], ty = y0 + bc.dy[p];
            if (g[p] == 0.f || tx < 0 || ty < 0 || tx >= w || ty >= h) continue;
            const int64_t off = ((bi * h + ty) * w + tx) * c;
            const float* tgt = pt + off;
            float* gtgt = pgt + off;
            const float gp = g[p];
            for (int64_t j = 0; j < c; ++j) {
              gref[j] += gp * tgt[j];
              gtgt[j] += gp * ref[j];
            }
          }
        }
      }
    }
  });
}

class LocalCorrFunction : public torch::autograd::Function<LocalCorrFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& f_ref,
                               const torch::Tensor& f_tgt, const torch::Tensor& coords, int64_t radius) {
    auto fr = f_ref.permute({0, 2, 3, 1}).contiguous();
    auto ft = f_tgt.permute({0, 2, 3, 1}).contiguous();
    auto co = coords.detach().contiguous();
    const int64_t k = L1BallSize(static_cast<int>(radius));
    auto out = torch::empty({f_ref.size(0), k, f_ref.size(2), f_ref.size(3)}, f_ref.options());
    LocalCorrForwardCpu(fr, ft, co, static_cast<int>(radius), out);
    ctx->save_for_backward({fr, ft, co});
    ctx->saved_data["radius"] = radius;
    return out;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grads) {
    auto saved = ctx->get_saved_variables();
    const int radius = static_cast<int>(ctx->saved_data["radius"].toInt());
    auto grad = grads[0].contiguous();
    auto gr = torch::zeros_like(saved[0]), gt = torch::zeros_like(saved[1]);
    LocalCorrBackwardCpu(saved[0], saved[1], saved[2], radius, grad, gr, gt);
    return {gr.permute({0, 3, 1, 2}), gt.permute({0, 3, 1, 2}), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor WindowLookupCpu(const torch::Tensor& map, const torch::Tensor& centre, int64_t radius) {
  return WindowLookupFunction::apply(map, centre, radius);
}

torch::Tensor LocalCorrelationCpu(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, const torch::Tensor& coords,
                                  int radius) {
  return LocalCorrFunction::apply(f_ref, f_tgt, coords, static_cast<int64_t>(radius));
}

namespace {

// Adds exp(v_j - m), weighted by 1 and by the target coordinates (gx_j, gy_j),
// for j in [begin, end) to the three sums: the scalar loop of global matching,
// and the AVX2 path's tail.
template <typename T>
void AddExpSums(const T* v, const float* gx, const float* gy, int64_t begin, int64_t end, float m, double* s,
                double* sx, double* sy) {
  for (int64_t j = begin; j < end; ++j) {
    const double e = std::exp(static_cast<double>(static_cast<float>(v[j]) - m));
    *s += e, *sx += e * gx[j], *sy += e * gy[j];
  }
}

// One row of global matching: the softmax of v[0..n) and the expected
// position under it, sum_j p_j (gx_j, gy_j). Scalar reference of the AVX2 path.
template <typename T>
void SoftArgmaxRow(const T* v, const float* gx, const float* gy, int64_t n, float* out_x, float* out_y) {
  float m = -std::numeric_limits<float>::infinity();
  for (int64_t j = 0; j < n; ++j) m = std::max(m, static_cast<float>(v[j]));
  double s = 0, sx = 0, sy = 0;
  AddExpSums(v, gx, gy, 0, n, m, &s, &sx, &sy);
  *out_x = static_cast<float>(sx / s);
  *out_y = static_cast<float>(sy / s);
}

using simd::Exp8;
using simd::Load8;
using simd::Sum8;

template <typename T>
__attribute__((target("avx2,fma"))) void SoftArgmaxRowAvx2(const T* v, const float* gx, const float* gy, int64_t n,
                                                           float* out_x, float* out_y) {
  const int64_t n8 = n / 8 * 8;
  __m256 mv = _mm256_set1_ps(-std::numeric_limits<float>::infinity());
  for (int64_t j = 0; j < n8; j += 8) mv = _mm256_max_ps(mv, Load8(v + j));
  float m = simd::Max8(mv);
  for (int64_t j = n8; j < n; ++j) m = std::max(m, static_cast<float>(v[j]));
  const __m256 mb = _mm256_set1_ps(m);
  __m256 s = _mm256_setzero_ps(), sx = _mm256_setzero_ps(), sy = _mm256_setzero_ps();
  for (int64_t j = 0; j < n8; j += 8) {
    const __m256 e = Exp8(_mm256_sub_ps(Load8(v + j), mb));
    s = _mm256_add_ps(s, e);
    sx = _mm256_fmadd_ps(e, _mm256_loadu_ps(gx + j), sx);
    sy = _mm256_fmadd_ps(e, _mm256_loadu_ps(gy + j), sy);
  }
  double ts = Sum8(s), tx = Sum8(sx), ty = Sum8(sy);
  AddExpSums(v, gx, gy, n8, n, m, &ts, &tx, &ty);
  *out_x = static_cast<float>(tx / ts);
  *out_y = static_cast<float>(ty / ts);
}

template <typename T>
void GlobalMatchingRows(const T* corr, int64_t b, int64_t n, int64_t w, float* flow) {
  std::vector<float> gx(n), gy(n);
  for (int64_t j = 0; j < n; ++j) gx[j] = static_cast<float>(j % w), gy[j] = static_cast<float>(j / w);
  const bool avx2 = simd::HasAvx2Fma();
  at::parallel_for(0, b * n, 16, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) {
      const int64_t bi = r / n, i = r % n;
      float x, y;
      if (avx2) SoftArgmaxRowAvx2(corr + r * n, gx.data(), gy.data(), n, &x, &y);
      else SoftArgmaxRow(corr + r * n, gx.data(), gy.data(), n, &x, &y);
      flow[(bi * 2) * n + i] = x - gx[i];
      flow[(bi * 2 + 1) * n + i] = y - gy[i];
    }
  });
}

}  // namespace

torch::Tensor GlobalMatchingFlowCpu(const torch::Tensor& corr, int64_t h, int64_t w) {
  const int64_t b = corr.size(0), n = h * w;
  TORCH_CHECK(corr.dim() == 3 && corr.size(1) == n && corr.size(2) == n && corr.device().is_cpu(),
              "GlobalMatchingFlowCpu: corr must be a CPU [B,HW,HW]");
  const torch::Tensor c = corr.contiguous();
  auto flow = torch::empty({b, 2, h, w}, corr.options().dtype(torch::kFloat32));
  if (c.scalar_type() == torch::kBFloat16) {
    GlobalMatchingRows(c.data_ptr<c10::BFloat16>(), b, n, w, flow.data_ptr<float>());
  } else {
    TORCH_CHECK(c.scalar_type() == torch::kFloat32, "GlobalMatchingFlowCpu: float32 or bfloat16 volumes only");
    GlobalMatchingRows(c.data_ptr<float>(), b, n, w, flow.data_ptr<float>());
  }
  return flow;
}

}  // namespace rgm
