#include "network/transformer.h"

#include "network/attention_kernels.h"

#include <cmath>

namespace nn = torch::nn;

namespace rgm {

namespace {
// Score given to pairs of pixels a shifted window must not connect (GMFlow: -100).
constexpr double kMaskedScore = -100.0;
}  // namespace

torch::Tensor SinePositionEncoding(int64_t channels, int64_t height, int64_t width,
                                   const torch::TensorOptions& options) {
  TORCH_CHECK(channels % 4 == 0, "SinePositionEncoding: channels must be divisible by 4");
  const int64_t npf = channels / 2;
  const double scale = 2.0 * M_PI, eps = 1e-6;
  auto y = (torch::arange(1, height + 1, options) / (height + eps) * scale).view({height, 1, 1});
  auto x = (torch::arange(1, width + 1, options) / (width + eps) * scale).view({1, width, 1});
  auto i = torch::arange(npf, options);
  auto dim_t = torch::pow(10000.0, 2.0 * torch::floor(i / 2) / npf);  // [npf]
  auto embed = [&](const torch::Tensor& t) {
    auto p = t / dim_t;  // [.., .., npf]
    auto s = p.index({"...", torch::indexing::Slice(0, torch::indexing::None, 2)}).sin();
    auto c = p.index({"...", torch::indexing::Slice(1, torch::indexing::None, 2)}).cos();
    return torch::stack({s, c}, -1).flatten(-2);  // interleaved sin, cos
  };
  auto py = embed(y).expand({height, width, npf});
  auto px = embed(x).expand({height, width, npf});
  return torch::cat({py, px}, -1).permute({2, 0, 1}).contiguous();  // [C, h, w]
}

torch::Tensor SplitWindows(const torch::Tensor& x, int64_t k) {
  const int64_t b = x.size(0), h = x.size(1), w = x.size(2), c = x.size(3);
  return x.view({b, k, h / k, k, w / k, c}).permute({0, 1, 3, 2, 4, 5}).reshape({b * k * k, h / k, w / k, c});
}

torch::Tensor MergeWindows(const torch::Tensor& x, int64_t k) {
  const int64_t bk = x.size(0), hk = x.size(1), wk = x.size(2), c = x.size(3);
  const int64_t b = bk / (k * k);
  return x.view({b, k, k, hk, wk, c}).permute({0, 1, 3, 2, 4, 5}).reshape({b, k * hk, k * wk, c});
}

torch::Tensor ShiftedWindowLabels(int64_t height, int64_t width, int64_t splits) {
  const int64_t wh = height / splits, ww = width / splits;
  const int64_t sh = wh / 2, sw = ww / 2;
  // Region labels: [0, H-wh), [H-wh, H-sh), [H-sh, H) and the same along x.
  auto label_axis = [](int64_t n, int64_t win, int64_t shift) {
    std::vector<int64_t> labels(n);
    for (int64_t i = 0; i < n; ++i) labels[i] = i < n - win ? 0 : (i < n - shift ? 1 : 2);
    return labels;
  };
  const auto ly = label_axis(height, wh, sh), lx = label_axis(width, ww, sw);
  auto img = torch::empty({1, height, width, 1}, torch::kInt8);
  auto acc = img.accessor<int8_t, 4>();
  for (int64_t y = 0; y < height; ++y)
    for (int64_t x = 0; x < width; ++x) acc[0][y][x][0] = static_cast<int8_t>(ly[y] * 3 + lx[x]);
  return SplitWindows(img, splits).reshape({splits * splits, wh * ww});
}

torch::Tensor ShiftedWindowMask(int64_t height, int64_t width, int64_t splits, const torch::Device& device) {
  const auto windows = ShiftedWindowLabels(height, width, splits).to(device);
  return windows.unsqueeze(2) != windows.unsqueeze(1);  // [K*K, N, N] bool
}

torch::Tensor WindowAttention(const torch::Tensor& q, const torch::Tensor& k,
                              const torch::Tensor& v, int64_t h, int64_t w, int64_t splits,
                              bool shift) {
  const int64_t b = q.size(0), c = q.size(2);
  auto q4 = q.view({b, h, w, c}), k4 = k.view({b, h, w, c}), v4 = v.view({b, h, w, c});
  const int64_t sh = h / splits / 2, sw = w / splits / 2;
  if (shift) {
    q4 = torch::roll(q4, {-sh, -sw}, {1, 2});
    k4 = torch::roll(k4, {-sh, -sw}, {1, 2});
    v4 = torch::roll(v4, {-sh, -sw}, {1, 2});
  }
  const int64_t n = (h / splits) * (w / splits);
  auto qw = SplitWindows(q4 * (1.0 / std::sqrt(static_cast<double>(c))), splits).reshape({-1, n, c});
  auto kw = SplitWindows(k4, splits).reshape({-1, n, c});
  auto vw = SplitWindows(v4, splits).reshape({-1, n, c});
  auto scores = torch::matmul(qw, kw.transpose(1, 2));  // [B*K*K, N, N], scaled by 1/sqrt(C) via q
  // The score tensors are the largest of the network (at 1024x768 each is
  // 300 MB), so without autograd they are masked and normalised in place:
  // on CPU each row in one pass (in float32, rounded once), elsewhere by
  // LibTorch's operators.
  const bool in_place = !torch::GradMode::is_enabled();
  torch::Tensor attention;
  const bool cpu_kernel = in_place && scores.device().is_cpu() && scores.is_contiguous() &&
                          (scores.scalar_type() == torch::kFloat32 || scores.scalar_type() == torch::kBFloat16);
  if (cpu_kernel) {
    SoftmaxRowsInPlaceCpu(scores, shift ? ShiftedWindowLabels(h, w, splits) : torch::Tensor(), kMaskedScore);
    attention = scores;
  } else {
    if (shift) {
      const auto mask = ShiftedWindowMask(h, w, splits, scores.device()).unsqueeze(0);  // [1, K*K, N, N]
      auto view = scores.view({b, splits * splits, n, n});
      scores = (in_place ? view.masked_fill_(mask, kMaskedScore) : view.masked_fill(mask, kMaskedScore))
                   .view({-1, n, n});
    }
    if (in_place) {
      scores.sub_(scores.amax(-1, true)).exp_();
      attention = scores.div_(scores.sum(-1, true));
    } else {
      attention = torch::softmax(scores, -1);
    }
  }
  auto out = torch::matmul(attention, vw);  // [B*K*K, N, C]
  out = MergeWindows(out.view({-1, h / splits, w / splits, c}), splits);
  if (shift) out = torch::roll(out, {sh, sw}, {1, 2});
  return out.reshape({b, h * w, c});
}

TransformerLayerImpl::TransformerLayerImpl(int dim, int ffn_expansion, bool with_ffn) {
  auto linear = [dim](int in, int out) { return nn::Linear(nn::LinearOptions(in, out).bias(false)); };
  q_ = register_module("q", linear(dim, dim));
  k_ = register_module("k", linear(dim, dim));
  v_ = register_module("v", linear(dim, dim));
  merge_ = register_module("merge", linear(dim, dim));
  norm1_ = register_module("norm1", nn::LayerNorm(nn::LayerNormOptions({dim})));
  if (with_ffn) {
    const int hidden = 2 * dim * ffn_expansion;
    mlp_ = register_module("mlp", nn::Sequential(linear(2 * dim, hidden), nn::GELU(), linear(hidden, dim)));
    norm2_ = register_module("norm2", nn::LayerNorm(nn::LayerNormOptions({dim})));
  }
}

torch::Tensor TransformerLayerImpl::forward(const torch::Tensor& source, const torch::Tensor& target,
                                            int64_t h, int64_t w, int64_t splits, bool shift) {
  // LibTorch 1.13's layer norm on CPU takes no bfloat16 input with float32
  // weights (autocast, network/precision.h): normalise in float32.
  const auto norm = [](nn::LayerNorm& layer, const torch::Tensor& x) {
    return x.scalar_type() == torch::kBFloat16 ? layer(x.to(torch::kFloat32)).to(torch::kBFloat16) : layer(x);
  };
  auto message = WindowAttention(q_(source), k_(target), v_(target), h, w, splits, shift);
  message = norm(norm1_, merge_(message));
  if (mlp_) message = norm(norm2_, mlp_->forward(torch::cat({source, message.to(source.scalar_type())}, -1)));
  return source + message;
}

TransformerBlockImpl::TransformerBlockImpl(int dim, int ffn_expansion) {
  self_attn_ = register_module("self_attn", TransformerLayer(dim, ffn_expansion, false));
  cross_attn_ = register_module("cross_attn", TransformerLayer(dim, ffn_expansion, true));
}

torch::Tensor TransformerBlockImpl::forward(const torch::Tensor& source, const torch::Tensor& target,
                                            int64_t h, int64_t w, int64_t splits, bool shift) {
  return CrossAttend(SelfAttend(source, h, w, splits, shift), target, h, w, splits, shift);
}

torch::Tensor TransformerBlockImpl::SelfAttend(const torch::Tensor& source, int64_t h, int64_t w, int64_t splits,
                                               bool shift) {
  return self_attn_(source, source, h, w, splits, shift);
}

torch::Tensor TransformerBlockImpl::CrossAttend(const torch::Tensor& attended, const torch::Tensor& target, int64_t h,
                                                int64_t w, int64_t splits, bool shift) {
  return cross_attn_(attended, target, h, w, splits, shift);
}

FeatureTransformerImpl::FeatureTransformerImpl(int dim, int layers, int splits, int ffn_expansion)
    : dim_(dim), splits_(splits) {
  blocks_ = register_module("blocks", nn::ModuleList());
  for (int i = 0; i < layers; ++i) blocks_->push_back(TransformerBlock(dim, ffn_expansion));
}

torch::Tensor FeatureTransformerImpl::Tokens(const torch::Tensor& f) const {
  TORCH_CHECK(f.dim() == 4 && f.size(1) == dim_, "FeatureTransformer: expected [B,", dim_, ",H,W] maps");
  const int64_t c = f.size(1), h = f.size(2), w = f.size(3);
  TORCH_CHECK(h % (2 * splits_) == 0 && w % (2 * splits_) == 0,
              "FeatureTransformer: H and W must be multiples of ", 2 * splits_);
  auto pos = SinePositionEncoding(c, h / splits_, w / splits_, f.options()).repeat({1, splits_, splits_});
  return (f + pos).flatten(2).transpose(1, 2);  // [B, H*W, C]
}

torch::Tensor FeatureTransformerImpl::FirstSelfAttention(const torch::Tensor& f) {
  if (blocks_->size() == 0) return {};
  return blocks_[0]->as<TransformerBlock>()->SelfAttend(Tokens(f), f.size(2), f.size(3), splits_, false);
}

std::pair<torch::Tensor, torch::Tensor> FeatureTransformerImpl::forward(const torch::Tensor& f0,
                                                                       const torch::Tensor& f1) {
  TORCH_CHECK(f0.sizes() == f1.sizes() && f0.dim() == 4 && f0.size(1) == dim_,
              "FeatureTransformer: expected two [B,", dim_, ",H,W] maps of one size");
  if (blocks_->size() == 0) return {f0, f1};
  return ForwardFromFirst(f0, f1, FirstSelfAttention(torch::cat({f0, f1}, 0)));
}

std::pair<torch::Tensor, torch::Tensor> FeatureTransformerImpl::ForwardFromFirst(const torch::Tensor& f0,
                                                                                const torch::Tensor& f1,
                                                                                const torch::Tensor& first) {
  TORCH_CHECK(f0.sizes() == f1.sizes() && f0.dim() == 4 && f0.size(1) == dim_,
              "FeatureTransformer: expected two [B,", dim_, ",H,W] maps of one size");
  if (blocks_->size() == 0) return {f0, f1};
  const int64_t b = f0.size(0), c = f0.size(1), h = f0.size(2), w = f0.size(3);
  TORCH_CHECK(first.dim() == 3 && first.size(0) == 2 * b && first.size(1) == h * w && first.size(2) == c,
              "FeatureTransformer: the first self-attention does not belong to these maps");
  // Each block's cross-attention attends to the other image as the block
  // received it (GMFlow): the first block's, to the tokens before its self-attention.
  const auto swap = [b](const torch::Tensor& x) { return torch::cat({x.slice(0, b), x.slice(0, 0, b)}, 0); };
  torch::Tensor x = first;
  for (size_t i = 0; i < blocks_->size(); ++i) {
    const bool shift = splits_ > 1 && i % 2 == 1;
    auto* block = blocks_[i]->as<TransformerBlock>();
    const torch::Tensor target = swap(i == 0 ? Tokens(torch::cat({f0, f1}, 0)) : x);
    if (i > 0) x = block->SelfAttend(x, h, w, splits_, shift);
    x = block->CrossAttend(x, target, h, w, splits_, shift);
  }
  auto out = x.transpose(1, 2).reshape({2 * b, c, h, w});
  return {out.slice(0, 0, b), out.slice(0, b)};
}

}  // namespace rgm
