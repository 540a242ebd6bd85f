#include "network/update.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>

#include "network/simd.h"

namespace nn = torch::nn;
namespace F = torch::nn::functional;

namespace rgm {
namespace {
nn::Conv2d Conv(int in, int out, int k) { return nn::Conv2d(nn::Conv2dOptions(in, out, k).padding(k / 2)); }
}  // namespace

MotionEncoderImpl::MotionEncoderImpl(int corr_channels, int motion_dim) {
  const int cc = motion_dim, cf = motion_dim / 2;
  convc1_ = register_module("convc1", Conv(corr_channels, cc, 1));
  convf1_ = register_module("convf1", Conv(2, cf, 7));
  convf2_ = register_module("convf2", Conv(cf, cf / 2 > 0 ? cf / 2 : 1, 3));
  conv_ = register_module("conv", Conv(cc + (cf / 2 > 0 ? cf / 2 : 1), motion_dim - 2, 3));
}

torch::Tensor MotionEncoderImpl::forward(const torch::Tensor& corr, const torch::Tensor& flow) {
  auto c = torch::relu(convc1_(corr));
  auto f = torch::relu(convf2_(torch::relu(convf1_(flow))));
  auto m = torch::relu(conv_(torch::cat({c, f}, 1)));
  // The flow in the convolutions' type: the next convolution casts it so
  // anyway, and a concatenation of mixed types takes a slow copy.
  return torch::cat({m, flow.to(m.scalar_type())}, 1);
}

ConvGRUImpl::ConvGRUImpl(int hidden_dim, int input_dim, int gate_kernel) : hidden_dim_(hidden_dim) {
  convzr_ = register_module("convzr", Conv(hidden_dim + input_dim, 2 * hidden_dim, gate_kernel));
  convq_ = register_module("convq", Conv(hidden_dim + input_dim, hidden_dim, 3));
}

torch::Tensor ConvGRUImpl::forward(const torch::Tensor& h, const torch::Tensor& x) {
  auto zr = torch::sigmoid(convzr_(torch::cat({h, x}, 1)));
  auto z = zr.slice(1, 0, hidden_dim_), r = zr.slice(1, hidden_dim_);
  auto q = torch::tanh(convq_(torch::cat({r * h, x}, 1)));
  return (1 - z) * h + z * q;
}

UpdateBlockImpl::UpdateBlockImpl(int corr_channels, int hidden_dim, int context_dim, int motion_dim,
                                 int gate_kernel, int head, bool with_mask) {
  encoder_ = register_module("encoder", MotionEncoder(corr_channels, motion_dim));
  gru_ = register_module("gru", ConvGRU(hidden_dim, context_dim + motion_dim, gate_kernel));
  flow_head_ = register_module("flow_head", nn::Sequential(Conv(hidden_dim, head, 3), nn::ReLU(), Conv(head, 2, 3)));
  if (with_mask) {
    mask_head_ = register_module("mask_head",
                                 nn::Sequential(Conv(hidden_dim, head, 3), nn::ReLU(), Conv(head, 9 * 4, 1)));
  }
}

UpdateBlockImpl::Output UpdateBlockImpl::forward(const torch::Tensor& hidden, const torch::Tensor& context,
                                                 const torch::Tensor& corr, const torch::Tensor& flow) {
  auto motion = encoder_(corr, flow);
  Output out;
  out.hidden = gru_(hidden, torch::cat({context, motion}, 1));
  out.delta = flow_head_->forward(out.hidden);
  if (mask_head_) out.mask = 0.25 * mask_head_->forward(out.hidden);  // RAFT's gradient scaling
  return out;
}

namespace {

// The reference: LibTorch's operators (autograd, any device).
torch::Tensor ConvexUpsample2Reference(const torch::Tensor& flow, const torch::Tensor& mask) {
  const int64_t b = flow.size(0), h = flow.size(2), w = flow.size(3);
  auto m = torch::softmax(mask.view({b, 1, 9, 2, 2, h, w}), 2);
  auto patches = F::unfold(2.0 * flow, F::UnfoldFuncOptions({3, 3}).padding(1));  // [B, 2*9, H*W]
  patches = patches.view({b, 2, 9, 1, 1, h, w});
  auto up = (m * patches).sum(2);                 // [B, 2, 2, 2, H, W]
  up = up.permute({0, 1, 4, 2, 5, 3});            // [B, 2, H, 2, W, 2]
  return up.reshape({b, 2, 2 * h, 2 * w});
}

// One coarse pixel: the 36 mask values m (channel k * 4 + s: neighbour k of
// the 3 x 3, sub-pixel s = 2 dy + dx) give the four sub-pixels' softmax
// weights over the neighbours; fx, fy hold 2 x the neighbours' flow (0
// outside the map). Writes the four sub-pixels' flow, lanes s.
void UpsamplePixel(const float* m, const float* fx, const float* fy, float* ox, float* oy) {
  float mx[4], sum[4] = {0, 0, 0, 0}, e[9][4];
  for (int s = 0; s < 4; ++s) {
    mx[s] = m[s];
    for (int k = 1; k < 9; ++k) mx[s] = std::max(mx[s], m[k * 4 + s]);
  }
  for (int k = 0; k < 9; ++k)
    for (int s = 0; s < 4; ++s) sum[s] += e[k][s] = std::exp(m[k * 4 + s] - mx[s]);
  for (int s = 0; s < 4; ++s) {
    float x = 0, y = 0;
    for (int k = 0; k < 9; ++k) x += e[k][s] * fx[k], y += e[k][s] * fy[k];
    ox[s] = x / sum[s], oy[s] = y / sum[s];
  }
}

__attribute__((target("avx2,fma"))) void UpsamplePixelAvx2(const float* m, const float* fx, const float* fy,
                                                           float* ox, float* oy) {
  // Neighbours two at a time: lanes 0-3 neighbour k, lanes 4-7 neighbour k + 1.
  __m256 v[5];
  for (int p = 0; p < 4; ++p) v[p] = _mm256_loadu_ps(m + 8 * p);
  const __m128 last = _mm_loadu_ps(m + 32);
  v[4] = _mm256_set_m128(last, last);
  __m128 mx = last;
  for (int p = 0; p < 4; ++p) {
    mx = _mm_max_ps(mx, _mm_max_ps(_mm256_castps256_ps128(v[p]), _mm256_extractf128_ps(v[p], 1)));
  }
  const __m256 mx8 = _mm256_set_m128(mx, mx);
  __m256 sum = _mm256_setzero_ps(), x = _mm256_setzero_ps(), y = _mm256_setzero_ps();
  for (int p = 0; p < 5; ++p) {
    __m256 e = simd::Exp8(_mm256_sub_ps(v[p], mx8));
    const int k = 2 * p;
    __m256 wx, wy;
    if (p < 4) {
      wx = _mm256_set_m128(_mm_set1_ps(fx[k + 1]), _mm_set1_ps(fx[k]));
      wy = _mm256_set_m128(_mm_set1_ps(fy[k + 1]), _mm_set1_ps(fy[k]));
    } else {
      e = _mm256_blend_ps(e, _mm256_setzero_ps(), 0xF0);  // neighbour 9 does not exist
      wx = _mm256_castps128_ps256(_mm_set1_ps(fx[k]));
      wy = _mm256_castps128_ps256(_mm_set1_ps(fy[k]));
    }
    sum = _mm256_add_ps(sum, e);
    x = _mm256_fmadd_ps(e, wx, x);
    y = _mm256_fmadd_ps(e, wy, y);
  }
  const __m128 s = simd::AddHalves(sum);
  _mm_storeu_ps(ox, _mm_div_ps(simd::AddHalves(x), s));
  _mm_storeu_ps(oy, _mm_div_ps(simd::AddHalves(y), s));
}

// CPU inference: every coarse pixel once, the mask read channels-last.
torch::Tensor ConvexUpsample2Cpu(const torch::Tensor& flow, const torch::Tensor& mask) {
  const int64_t b = flow.size(0), h = flow.size(2), w = flow.size(3);
  const torch::Tensor f = flow.to(torch::kFloat32).contiguous();
  const torch::Tensor m = mask.to(torch::kFloat32).permute({0, 2, 3, 1}).contiguous();  // [B, H, W, 36]
  auto out = torch::empty({b, 2, 2 * h, 2 * w}, f.options());
  const float* pf = f.data_ptr<float>();
  const float* pm = m.data_ptr<float>();
  float* po = out.data_ptr<float>();
  const bool avx2 = simd::HasAvx2Fma();
  at::parallel_for(0, b * h, 4, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t bi = row / h, y = row % h;
      const float* fxp = pf + (bi * 2) * h * w;
      const float* fyp = fxp + h * w;
      float* oxp = po + (bi * 2) * 4 * h * w;
      float* oyp = oxp + 4 * h * w;
      for (int64_t x = 0; x < w; ++x) {
        float fx[9], fy[9], ox[4], oy[4];
        for (int k = 0; k < 9; ++k) {
          const int64_t yy = y + k / 3 - 1, xx = x + k % 3 - 1;
          const bool inside = yy >= 0 && yy < h && xx >= 0 && xx < w;
          fx[k] = inside ? 2.0f * fxp[yy * w + xx] : 0.0f;
          fy[k] = inside ? 2.0f * fyp[yy * w + xx] : 0.0f;
        }
        const float* mp = pm + (row * w + x) * 36;
        if (avx2) UpsamplePixelAvx2(mp, fx, fy, ox, oy);
        else UpsamplePixel(mp, fx, fy, ox, oy);
        for (int s = 0; s < 4; ++s) {
          const int64_t at = (2 * y + s / 2) * 2 * w + 2 * x + s % 2;
          oxp[at] = ox[s], oyp[at] = oy[s];
        }
      }
    }
  });
  return out;
}

}  // namespace

torch::Tensor ConvexUpsample2(const torch::Tensor& flow, const torch::Tensor& mask) {
  const bool fast = !torch::GradMode::is_enabled() && flow.device().is_cpu() && mask.device().is_cpu() &&
                    flow.dim() == 4 && flow.size(1) == 2 && mask.dim() == 4 && mask.size(1) == 36;
  return fast ? ConvexUpsample2Cpu(flow, mask) : ConvexUpsample2Reference(flow, mask);
}

}  // namespace rgm
