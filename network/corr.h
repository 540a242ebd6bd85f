// Correlation: the all-pairs pyramid at 1/8 with RAFT lookups, global
// matching for the initial flow, and local correlation over an L1 ball at the
// finer scales. All weightless.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "network/corr_kernels.h"

namespace rgm {

// All-pairs correlation C = F_r F_t^T / sqrt(D) of two [B, D, H, W] maps,
// average-pooled over the target axes into `levels` levels.
class CorrPyramid {
 public:
  // bfloat16 (CPU inference): the products and the stored levels in
  // bfloat16, half the memory; lookups and global matching still return float32.
  CorrPyramid(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, int levels, int radius, bool bfloat16 = false);

  // coords: [B, 2, H, W] target positions at 1/8. Returns the (2r+1)^2 values
  // around coords/2^l at every level l: [B, levels * (2r+1)^2, H, W].
  torch::Tensor Lookup(const torch::Tensor& coords) const;
  int Channels() const { return levels_ * (2 * radius_ + 1) * (2 * radius_ + 1); }

  // Level-0 correlation [B, H*W, H*W] (float32, or bfloat16 when made so).
  const torch::Tensor& Full() const { return full_; }
  // Level l of the pyramid, [B*H*W, 1, h_l, w_l].
  const torch::Tensor& Level(int l) const { return pyramid_.at(l); }

 private:
  int levels_;
  int radius_;
  int64_t batch_, height_, width_;
  torch::Tensor full_;
  std::vector<torch::Tensor> pyramid_;  // [B*H*W, 1, H/2^l, W/2^l]
};

// The same pyramid and lookups without the [HW, HW] volume (RAFT's
// "alternate" correlation): by linearity, average-pooling the correlation
// over the target equals correlating with average-pooled target features, so
// each lookup takes dot products with the pooled target maps on the fly.
// Memory O(HW * D) instead of O((HW)^2); forward only (inference), CPU
// float32. Lookup() equals CorrPyramid's to rounding.
class OnTheFlyCorrPyramid {
 public:
  OnTheFlyCorrPyramid(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, int levels, int radius);
  torch::Tensor Lookup(const torch::Tensor& coords) const;
  int Channels() const { return levels_ * (2 * radius_ + 1) * (2 * radius_ + 1); }

 private:
  int levels_;
  int radius_;
  torch::Tensor ref_;                // [B, H, W, D] scaled by 1/sqrt(D)
  std::vector<torch::Tensor> tgt_;   // [B, H/2^l, W/2^l, D]
};

// Bytes the all-pairs volume and its pyramid would take for [B, D, H, W] maps,
// `element_bytes` a correlation (4: float32, 2: the bfloat16 volume).
int64_t CorrPyramidBytes(int64_t batch, int64_t height, int64_t width, int64_t element_bytes = 4);

// Flow from global matching: softmax over all target pixels of the
// correlation, expected target position minus source position (GMFlow).
// corr: [B, H*W, H*W]; returns [B, 2, H, W]. Row chunks bound the memory.
// On CPU without autograd, corr_kernels.h's one-pass kernel; elsewhere the
// reference below (LibTorch's softmax in row chunks).
torch::Tensor GlobalMatchingFlow(const torch::Tensor& corr, int64_t height, int64_t width);
torch::Tensor GlobalMatchingFlowReference(const torch::Tensor& corr, int64_t height, int64_t width);
// The same from the feature maps [B, D, H, W], the correlation made one row
// chunk at a time (never whole).
torch::Tensor GlobalMatchingFlowFromFeatures(const torch::Tensor& f_ref, const torch::Tensor& f_tgt);

// Offsets (dx, dy) with |dx| + |dy| <= radius, in a fixed order: [K, 2].
torch::Tensor L1BallOffsets(int radius);

// Local correlation over the L1 ball: for every reference pixel, the dot
// product / sqrt(D) with the target features sampled bilinearly at
// coords + offset. f_ref, f_tgt: [B, D, H, W]; coords: [B, 2, H, W].
// Returns [B, K, H, W], K = L1BallSize(radius).
// On CPU a dedicated kernel (forward and backward); elsewhere, and as the
// reference it is tested against, bilinear sampling with grid_sample.
torch::Tensor LocalCorrelation(const torch::Tensor& f_ref, const torch::Tensor& f_tgt,
                               const torch::Tensor& coords, int radius);
torch::Tensor LocalCorrelationReference(const torch::Tensor& f_ref, const torch::Tensor& f_tgt,
                                        const torch::Tensor& coords, int radius);

}  // namespace rgm
