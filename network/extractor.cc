#include "network/extractor.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <utility>

namespace nn = torch::nn;

namespace rgm {
namespace {
nn::Conv2d Conv(int in, int out, int k, int stride = 1) {
  return nn::Conv2d(nn::Conv2dOptions(in, out, k).stride(stride).padding(k / 2));
}
nn::InstanceNorm2d Norm(int dim) { return nn::InstanceNorm2d(nn::InstanceNorm2dOptions(dim)); }

// Mean and 1 / standard deviation of each channel of each map of v
// ([B, N, C] float32 contiguous: channels-last pixels), [B, 1, C] each. Every
// sum runs over the pixels in order, in double, one thread per channel
// group: the same bits for any thread count and batch (a cached image's
// features are the ones computed beside its pair's other image), which
// LibTorch's parallel reductions do not give.
std::pair<torch::Tensor, torch::Tensor> ChannelStatistics(const torch::Tensor& v, double eps) {
  const int64_t b = v.size(0), n = v.size(1), c = v.size(2);
  constexpr int64_t kGroup = 8;
  const int64_t groups = (c + kGroup - 1) / kGroup;
  auto mean = torch::empty({b, 1, c}, v.options()), rstd = torch::empty({b, 1, c}, v.options());
  const float* x = v.data_ptr<float>();
  float* m = mean.data_ptr<float>();
  float* r = rstd.data_ptr<float>();
  at::parallel_for(0, b * groups, 1, [&](int64_t begin, int64_t end) {
    for (int64_t t = begin; t < end; ++t) {
      const int64_t bi = t / groups, c0 = (t % groups) * kGroup, width = std::min(kGroup, c - c0);
      const float* base = x + bi * n * c + c0;
      double sum[kGroup] = {}, sq[kGroup] = {};
      for (int64_t i = 0; i < n; ++i)
        for (int64_t k = 0; k < width; ++k) sum[k] += base[i * c + k];
      for (int64_t k = 0; k < width; ++k) sum[k] /= static_cast<double>(n);
      for (int64_t i = 0; i < n; ++i)
        for (int64_t k = 0; k < width; ++k) {
          const double d = base[i * c + k] - sum[k];
          sq[k] += d * d;
        }
      for (int64_t k = 0; k < width; ++k) {
        m[bi * c + c0 + k] = static_cast<float>(sum[k]);
        r[bi * c + c0 + k] = static_cast<float>(1.0 / std::sqrt(sq[k] / static_cast<double>(n) + eps));
      }
    }
  });
  return {mean, rstd};
}

// Instance norm (no affine weights, no running statistics). Without autograd
// on channels-last maps, from ChannelStatistics, which keeps them
// channels-last: LibTorch's instance norm returns contiguous maps, and
// oneDNN then reorders every following convolution's input and falls back
// to slower kernels (BENCHMARKS.md).
torch::Tensor Normalize(nn::InstanceNorm2d& norm, const torch::Tensor& x) {
  if (torch::GradMode::is_enabled() || !x.is_contiguous(torch::MemoryFormat::ChannelsLast) || !x.device().is_cpu()) {
    return norm(x);
  }
  const int64_t b = x.size(0), c = x.size(1), h = x.size(2), w = x.size(3);
  // [B, H*W, C]: a view of x when x is float32, a float32 copy of a bfloat16 x.
  const auto v = x.permute({0, 2, 3, 1}).reshape({b, h * w, c}).to(torch::kFloat32).contiguous();
  const auto [mean, rstd] = ChannelStatistics(v, norm->options.eps());
  return ((v - mean) * rstd).to(x.scalar_type()).view({b, h, w, c}).permute({0, 3, 1, 2});  // channels-last
}
}  // namespace

ResidualBlockImpl::ResidualBlockImpl(int in_dim, int out_dim, int stride) {
  conv1_ = register_module("conv1", Conv(in_dim, out_dim, 3, stride));
  conv2_ = register_module("conv2", Conv(out_dim, out_dim, 3));
  norm1_ = register_module("norm1", Norm(out_dim));
  norm2_ = register_module("norm2", Norm(out_dim));
  if (stride != 1 || in_dim != out_dim) {
    down_ = register_module("down", nn::Conv2d(nn::Conv2dOptions(in_dim, out_dim, 1).stride(stride)));
    norm3_ = register_module("norm3", Norm(out_dim));
  }
}

torch::Tensor ResidualBlockImpl::forward(const torch::Tensor& x) {
  auto y = torch::relu(Normalize(norm1_, conv1_(x)));
  y = torch::relu(Normalize(norm2_, conv2_(y)));
  auto skip = down_ ? Normalize(norm3_, down_(x)) : x;
  return torch::relu(skip + y);
}

FeaturePyramidImpl::FeaturePyramidImpl(const RGMOptions& o) {
  const int c2 = o.cnn_dims[0], c4 = o.cnn_dims[1], c8 = o.cnn_dims[2];
  stem_ = register_module("stem", Conv(3, c2, 7, 2));
  stem_norm_ = register_module("stem_norm", Norm(c2));
  layer2_ = register_module("layer2", ResidualBlock(c2, c2, 1));
  layer4a_ = register_module("layer4a", ResidualBlock(c2, c4, 2));
  layer4b_ = register_module("layer4b", ResidualBlock(c4, c4, 1));
  layer8a_ = register_module("layer8a", ResidualBlock(c4, c8, 2));
  layer8b_ = register_module("layer8b", ResidualBlock(c8, c8, 1));
  out2_ = register_module("out2", nn::Conv2d(nn::Conv2dOptions(c2, o.feature_dims[2], 1)));
  out4_ = register_module("out4", nn::Conv2d(nn::Conv2dOptions(c4, o.feature_dims[1], 1)));
  out8_ = register_module("out8", nn::Conv2d(nn::Conv2dOptions(c8, o.feature_dims[0], 1)));
}

FeaturePyramidOutput FeaturePyramidImpl::forward(const torch::Tensor& image) {
  TORCH_CHECK(image.dim() == 4 && image.size(1) == 3, "FeaturePyramid: expected [B,3,H,W]");
  TORCH_CHECK(image.size(2) % 8 == 0 && image.size(3) % 8 == 0,
              "FeaturePyramid: H and W must be multiples of 8");
  auto x2 = torch::relu(Normalize(stem_norm_, stem_(image)));  // [B, c2, H/2, W/2]
  x2 = layer2_(x2);
  auto x4 = layer4b_(layer4a_(x2));  // [B, c4, H/4, W/4]
  auto x8 = layer8b_(layer8a_(x4));  // [B, c8, H/8, W/8]
  return {out8_(x8), out4_(x4), out2_(x2)};
}

}  // namespace rgm
