#include "network/corr.h"

#include <ATen/Parallel.h>
#include <array>
#include <cmath>
#include <map>

#include "network/corr_kernels.h"
#include "network/geometry.h"

namespace F = torch::nn::functional;

namespace rgm {

CorrPyramid::CorrPyramid(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, int levels, int radius,
                         bool bfloat16)
    : levels_(levels), radius_(radius) {
  TORCH_CHECK(f_ref.dim() == 4 && f_ref.sizes() == f_tgt.sizes(), "CorrPyramid: expected two [B,D,H,W]");
  batch_ = f_ref.size(0);
  const int64_t d = f_ref.size(1);
  height_ = f_ref.size(2);
  width_ = f_ref.size(3);
  TORCH_CHECK(!bfloat16 || (!f_ref.is_cuda() && !torch::GradMode::is_enabled()),
              "CorrPyramid: bfloat16 is for CPU inference");
  const auto stored = [&](const torch::Tensor& t) { return bfloat16 ? t.to(torch::kBFloat16) : t; };
  auto a = stored(f_ref.flatten(2).transpose(1, 2) * (1.0 / std::sqrt(static_cast<double>(d))));  // [B, HW, D]
  auto b = stored(f_tgt.flatten(2));                                                          // [B, D, HW]
  full_ = torch::matmul(a, b);                                                                // [B, HW, HW]
  pyramid_.push_back(full_.reshape({batch_ * height_ * width_, 1, height_, width_}));
  // Average pooling over the target's pixels is linear: level l is the
  // correlation with the target's features average-pooled l times -- the
  // same values as pooling the volume (RAFT), without reading it again.
  auto pooled = f_tgt;
  for (int l = 1; l < levels; ++l) {
    if (pooled.size(2) < 2 || pooled.size(3) < 2) break;
    pooled = F::avg_pool2d(pooled, F::AvgPool2dFuncOptions(2).stride(2));
    pyramid_.push_back(torch::matmul(a, stored(pooled.flatten(2)))
                           .reshape({batch_ * height_ * width_, 1, pooled.size(2), pooled.size(3)}));
  }
}


torch::Tensor CorrPyramid::Lookup(const torch::Tensor& coords) const {
  const int r = radius_;
  const int64_t n = batch_ * height_ * width_;
  const bool kernel = !coords.is_cuda() && coords.scalar_type() == torch::kFloat32;
  auto centre = coords.permute({0, 2, 3, 1}).reshape({n, 2});  // [n, (x, y)]
  torch::Tensor delta;
  if (!kernel) {
    auto d = torch::arange(-r, r + 1, coords.options());
    auto mesh = torch::meshgrid({d, d}, "ij");
    delta = torch::stack({mesh[1], mesh[0]}, 0).view({1, 2, 2 * r + 1, 2 * r + 1});  // (dx, dy)
  }
  std::vector<torch::Tensor> out;
  for (int l = 0; l < levels_; ++l) {
    torch::Tensor values;  // [n, (2r+1)^2]
    if (l < static_cast<int>(pyramid_.size())) {
      // Level l holds the target at 1/2^l; with avg-pooling by 2 the centre
      // of pooled pixel j is at 2j + 0.5 in level-0 pixels.
      auto c = (centre + 0.5) / std::pow(2.0, l) - 0.5;
      if (kernel) {
        values = WindowLookupCpu(pyramid_[l].squeeze(1), c, static_cast<int64_t>(r));
      } else {
        values = BilinearSample(pyramid_[l], c.view({n, 2, 1, 1}) + delta).view({n, -1});
      }
    } else {
      values = torch::zeros({n, (2 * r + 1) * (2 * r + 1)}, coords.options());
    }
    out.push_back(values.view({batch_, height_, width_, -1}));
  }
  return torch::cat(out, -1).permute({0, 3, 1, 2}).contiguous(torch::MemoryFormat::ChannelsLast);
}

OnTheFlyCorrPyramid::OnTheFlyCorrPyramid(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, int levels,
                                         int radius)
    : levels_(levels), radius_(radius) {
  TORCH_CHECK(f_ref.dim() == 4 && f_ref.sizes() == f_tgt.sizes(), "OnTheFlyCorrPyramid: expected two [B,D,H,W]");
  TORCH_CHECK(!f_ref.is_cuda() && f_ref.scalar_type() == torch::kFloat32, "OnTheFlyCorrPyramid: CPU float32 only");
  const double scale = 1.0 / std::sqrt(static_cast<double>(f_ref.size(1)));
  ref_ = (f_ref * scale).permute({0, 2, 3, 1}).contiguous();
  auto level = f_tgt;
  tgt_.push_back(level.permute({0, 2, 3, 1}).contiguous());
  for (int l = 1; l < levels; ++l) {
    if (level.size(2) < 2 || level.size(3) < 2) break;
    level = F::avg_pool2d(level, F::AvgPool2dFuncOptions(2).stride(2));
    tgt_.push_back(level.permute({0, 2, 3, 1}).contiguous());
  }
}

torch::Tensor OnTheFlyCorrPyramid::Lookup(const torch::Tensor& coords) const {
  const int64_t b = ref_.size(0), h = ref_.size(1), w = ref_.size(2), c = ref_.size(3);
  TORCH_CHECK(coords.dim() == 4 && coords.size(0) == b && coords.size(1) == 2 && coords.size(2) == h &&
                  coords.size(3) == w,
              "OnTheFlyCorrPyramid: coords must be [B,2,H,W]");
  const int r = radius_, side = 2 * r + 1, kk = side * side;
  auto co = coords.to(torch::kFloat32).contiguous();
  auto out = torch::zeros({b, levels_ * kk, h, w}, ref_.options());
  const float* pr = ref_.data_ptr<float>();
  const float* pc = co.data_ptr<float>();
  float* po = out.data_ptr<float>();
  for (size_t l = 0; l < tgt_.size(); ++l) {
    const torch::Tensor& t = tgt_[l];
    const int64_t ht = t.size(1), wt = t.size(2);
    const float* pt = t.data_ptr<float>();
    const float inv = 1.0f / static_cast<float>(1 << l);
    at::parallel_for(0, b * h, 1, [&](int64_t begin, int64_t end) {
      std::vector<float> v((side + 1) * (side + 1));
      for (int64_t row = begin; row < end; ++row) {
        const int64_t bi = row / h, y = row % h;
        for (int64_t x = 0; x < w; ++x) {
          // As CorrPyramid: pooled pixel j is centred at 2^l j + (2^l - 1) / 2.
          const float cx = (pc[((bi * 2 + 0) * h + y) * w + x] + 0.5f) * inv - 0.5f;
          const float cy = (pc[((bi * 2 + 1) * h + y) * w + x] + 0.5f) * inv - 0.5f;
          const float fx = std::floor(cx), fy = std::floor(cy);
          const float ax = cx - fx, ay = cy - fy;
          const int64_t x0 = static_cast<int64_t>(fx) - r, y0 = static_cast<int64_t>(fy) - r;
          const float* ref = pr + ((bi * h + y) * w + x) * c;
          for (int64_t j = 0; j <= side; ++j) {
            const int64_t ty = y0 + j;
            for (int64_t i = 0; i <= side; ++i) {
              const int64_t tx = x0 + i;
              v[j * (side + 1) + i] =
                  (tx >= 0 && ty >= 0 && tx < wt && ty < ht) ? Dot(ref, pt + ((bi * ht + ty) * wt + tx) * c, c) : 0.f;
            }
          }
          const float w00 = (1 - ax) * (1 - ay), w10 = ax * (1 - ay), w01 = (1 - ax) * ay, w11 = ax * ay;
          for (int64_t j = 0; j < side; ++j) {
            for (int64_t i = 0; i < side; ++i) {
              const float* p = v.data() + j * (side + 1) + i;
              po[((bi * levels_ * kk + l * kk + j * side + i) * h + y) * w + x] =
                  w00 * p[0] + w10 * p[1] + w01 * p[side + 1] + w11 * p[side + 2];
            }
          }
        }
      }
    });
  }
  return out;
}

int64_t CorrPyramidBytes(int64_t batch, int64_t height, int64_t width, int64_t element_bytes) {
  const int64_t n = height * width;
  return batch * n * n * element_bytes * 4 / 3;  // level 0 plus the pooled levels (1/4 + 1/16 + ...)
}

torch::Tensor GlobalMatchingFlowFromFeatures(const torch::Tensor& f_ref, const torch::Tensor& f_tgt) {
  TORCH_CHECK(f_ref.dim() == 4 && f_ref.sizes() == f_tgt.sizes(), "GlobalMatchingFlow: expected two [B,D,H,W]");
  const int64_t b = f_ref.size(0), d = f_ref.size(1), h = f_ref.size(2), w = f_ref.size(3), n = h * w;
  auto a = f_ref.flatten(2).transpose(1, 2) * (1.0 / std::sqrt(static_cast<double>(d)));  // [B, HW, D]
  auto t = f_tgt.flatten(2);                                                          // [B, D, HW]
  auto grid = CoordsGrid(1, h, w, f_ref.options()).view({2, n}).t();                   // [HW, 2]
  const int64_t chunk = 1024;
  std::vector<torch::Tensor> parts;
  for (int64_t start = 0; start < n; start += chunk) {
    const int64_t end = std::min(n, start + chunk);
    auto prob = torch::softmax(torch::matmul(a.slice(1, start, end), t), -1);  // [B, c, HW]
    parts.push_back(torch::matmul(prob, grid));                                 // [B, c, 2]
  }
  auto flow = torch::cat(parts, 1) - grid.unsqueeze(0);
  return flow.transpose(1, 2).reshape({b, 2, h, w});
}

torch::Tensor GlobalMatchingFlow(const torch::Tensor& corr, int64_t h, int64_t w) {
  const int64_t n = h * w;
  TORCH_CHECK(corr.dim() == 3 && corr.size(1) == n && corr.size(2) == n, "GlobalMatchingFlow: corr must be [B,HW,HW]");
  // Inference on CPU: one pass over each row, no probabilities kept.
  if (corr.device().is_cpu() && !(torch::GradMode::is_enabled() && corr.requires_grad()) &&
      (corr.scalar_type() == torch::kFloat32 || corr.scalar_type() == torch::kBFloat16)) {
    return GlobalMatchingFlowCpu(corr, h, w);
  }
  return GlobalMatchingFlowReference(corr, h, w);
}

torch::Tensor GlobalMatchingFlowReference(const torch::Tensor& corr, int64_t h, int64_t w) {
  const int64_t b = corr.size(0), n = h * w;
  auto grid = CoordsGrid(1, h, w, corr.options().dtype(torch::kFloat)).view({2, n}).t();  // [HW, 2]
  // Rows of the softmax at a time, kept cache-resident: at 640x448 global
  // matching took 83 ms a pair in chunks of 256 rows, 212 ms in chunks of 4096.
  const int64_t chunk = 256;
  std::vector<torch::Tensor> parts;
  for (int64_t start = 0; start < n; start += chunk) {
    const int64_t end = std::min(n, start + chunk);
    auto prob = torch::softmax(corr.slice(1, start, end), -1, torch::kFloat);  // [B, c, HW], float32 from any volume
    parts.push_back(torch::matmul(prob, grid));                 // [B, c, 2]
  }
  auto matched = torch::cat(parts, 1);  // [B, HW, 2]
  auto flow = matched - grid.unsqueeze(0);
  return flow.transpose(1, 2).reshape({b, 2, h, w});
}

torch::Tensor L1BallOffsets(int radius) {
  std::vector<float> values;
  for (int dy = -radius; dy <= radius; ++dy) {
    for (int dx = -radius; dx <= radius; ++dx) {
      if (std::abs(dx) + std::abs(dy) <= radius) {
        values.push_back(static_cast<float>(dx));
        values.push_back(static_cast<float>(dy));
      }
    }
  }
  return torch::tensor(values).view({-1, 2});
}


torch::Tensor LocalCorrelationReference(const torch::Tensor& f_ref, const torch::Tensor& f_tgt,
                                        const torch::Tensor& coords, int radius) {
  TORCH_CHECK(f_ref.dim() == 4 && f_ref.sizes() == f_tgt.sizes(), "LocalCorrelation: expected two [B,D,H,W]");
  const int64_t b = f_ref.size(0), d = f_ref.size(1), h = f_ref.size(2), w = f_ref.size(3);
  auto offsets = L1BallOffsets(radius).to(coords.options());  // [K, 2]
  const int64_t k = offsets.size(0);
  // Sample grid [B, 2, H, W*K]: pixel (y, x*K + i) holds coords(y, x) + offset i.
  auto grid = coords.unsqueeze(-1) + offsets.t().view({1, 2, 1, 1, k});  // [B, 2, H, W, K]
  auto sampled = BilinearSample(f_tgt, grid.view({b, 2, h, w * k}));      // [B, D, H, W*K]
  sampled = sampled.view({b, d, h, w, k});
  auto corr = (sampled * f_ref.unsqueeze(-1)).sum(1) / std::sqrt(static_cast<double>(d));  // [B, H, W, K]
  return corr.permute({0, 3, 1, 2}).contiguous();
}

torch::Tensor LocalCorrelation(const torch::Tensor& f_ref, const torch::Tensor& f_tgt,
                               const torch::Tensor& coords, int radius) {
  TORCH_CHECK(f_ref.dim() == 4 && f_ref.sizes() == f_tgt.sizes(), "LocalCorrelation: expected two [B,D,H,W]");
  TORCH_CHECK(coords.dim() == 4 && coords.size(1) == 2 && coords.size(2) == f_ref.size(2) &&
                  coords.size(3) == f_ref.size(3),
              "LocalCorrelation: coords must be [B,2,H,W]");
  if (f_ref.is_cuda() || f_ref.scalar_type() != torch::kFloat32) {
    return LocalCorrelationReference(f_ref, f_tgt, coords, radius);
  }
  return LocalCorrelationCpu(f_ref, f_tgt, coords.to(torch::kFloat32), radius);
}

}  // namespace rgm
