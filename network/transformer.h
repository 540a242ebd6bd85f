// Swin-style shifted-window self- and cross-attention, as GMFlow's feature
// transformer: single-head attention inside K x K windows, windows shifted by
// half a window on every other block, sine position encoding per window.
#pragma once

#include <torch/torch.h>

namespace rgm {

// Sine position encoding of a [C, h, w] window (C divisible by 4),
// normalised to [0, 2 pi] along each axis, as DETR / GMFlow.
torch::Tensor SinePositionEncoding(int64_t channels, int64_t height, int64_t width,
                                   const torch::TensorOptions& options);

// [B, H, W, C] -> [B*K*K, H/K, W/K, C] and back.
torch::Tensor SplitWindows(const torch::Tensor& x, int64_t splits);
torch::Tensor MergeWindows(const torch::Tensor& x, int64_t splits);

// The region of each pixel of each window after the cyclic shift, [K*K, N]
// int8 (N = H/K * W/K): pixels of different regions share a window only
// through the shift.
torch::Tensor ShiftedWindowLabels(int64_t height, int64_t width, int64_t splits);

// Boolean mask [K*K, N, N], true between pixels that a cyclic shift brought
// into one window from different regions (their scores are set to -100).
torch::Tensor ShiftedWindowMask(int64_t height, int64_t width, int64_t splits,
                                const torch::Device& device);

// Window attention of q over (k, v), all [B, H*W, C]; returns [B, H*W, C].
// Without autograd on CPU the softmax runs in place, masked in the same pass
// (network/attention_kernels.h).
torch::Tensor WindowAttention(const torch::Tensor& q, const torch::Tensor& k,
                              const torch::Tensor& v, int64_t height, int64_t width,
                              int64_t splits, bool shift);

class TransformerLayerImpl : public torch::nn::Module {
 public:
  TransformerLayerImpl(int dim, int ffn_expansion, bool with_ffn);
  // source attends to target; both [B, H*W, C].
  torch::Tensor forward(const torch::Tensor& source, const torch::Tensor& target, int64_t height,
                        int64_t width, int64_t splits, bool shift);

 private:
  torch::nn::Linear q_{nullptr}, k_{nullptr}, v_{nullptr}, merge_{nullptr};
  torch::nn::LayerNorm norm1_{nullptr}, norm2_{nullptr};
  torch::nn::Sequential mlp_{nullptr};
};
TORCH_MODULE(TransformerLayer);

// Self-attention then cross-attention with a feed-forward network.
class TransformerBlockImpl : public torch::nn::Module {
 public:
  TransformerBlockImpl(int dim, int ffn_expansion);
  torch::Tensor forward(const torch::Tensor& source, const torch::Tensor& target, int64_t height,
                        int64_t width, int64_t splits, bool shift);
  // The two halves of forward(): cross(self(source), target).
  torch::Tensor SelfAttend(const torch::Tensor& source, int64_t height, int64_t width, int64_t splits, bool shift);
  torch::Tensor CrossAttend(const torch::Tensor& attended, const torch::Tensor& target, int64_t height, int64_t width,
                            int64_t splits, bool shift);

 private:
  TransformerLayer self_attn_{nullptr}, cross_attn_{nullptr};
};
TORCH_MODULE(TransformerBlock);

class FeatureTransformerImpl : public torch::nn::Module {
 public:
  FeatureTransformerImpl(int dim, int layers, int splits, int ffn_expansion);
  // f0, f1: [B, C, H, W] with H, W divisible by 2 * splits. Updates both images
  // symmetrically (each attends to the other) and returns them.
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& f0, const torch::Tensor& f1);

  // The part of forward() that depends on one image alone: the first block's
  // self-attention of each map of f [N, C, H, W] (position encoding added),
  // [N, H*W, C]; undefined without blocks. forward(f0, f1) equals
  // ForwardFromFirst(f0, f1, FirstSelfAttention(cat(f0, f1))).
  torch::Tensor FirstSelfAttention(const torch::Tensor& f);
  // forward() from FirstSelfAttention's output for cat(f0, f1) ([2B, H*W, C]).
  std::pair<torch::Tensor, torch::Tensor> ForwardFromFirst(const torch::Tensor& f0, const torch::Tensor& f1,
                                                           const torch::Tensor& first);

 private:
  // [N, H*W, C] with the position encoding added.
  torch::Tensor Tokens(const torch::Tensor& f) const;
  int dim_;
  int splits_;
  torch::nn::ModuleList blocks_{nullptr};
};
TORCH_MODULE(FeatureTransformer);

}  // namespace rgm
