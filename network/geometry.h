// Coordinate grids, bilinear sampling, warping and flow resampling.
//
// Pixel convention inside the network: pixel (i, j) of a map has its centre
// at x = j, y = i (integer coordinates, first centre at 0). A map at 1/s of
// the input relates to it by x_full = s * x + (s - 1) / 2, so flows scale by s
// and resampling between scales uses align_corners=false. Conversion to
// COLMAP's keypoint convention (first centre at 0.5) happens in one place:
// sampling.h.
#pragma once

#include <torch/torch.h>

namespace rgm {

// [B, 2, H, W] with channel 0 = x (column), 1 = y (row).
torch::Tensor CoordsGrid(int64_t batch, int64_t height, int64_t width,
                         const torch::TensorOptions& options = torch::kFloat32);

// Samples `input` [B, C, H, W] at pixel coordinates `coords` [B, 2, h, w].
// Outside the map the result is zero. Returns [B, C, h, w].
torch::Tensor BilinearSample(const torch::Tensor& input, const torch::Tensor& coords);

// Samples `target` at grid + flow: the target seen from the reference.
torch::Tensor Warp(const torch::Tensor& target, const torch::Tensor& flow);

// Resizes a flow [B, 2, h, w] to [B, 2, H, W], scaling the vectors by the
// size ratio (bilinear, half-pixel convention).
torch::Tensor ResizeFlow(const torch::Tensor& flow, int64_t height, int64_t width);

// Bilinear resize of features [B, C, h, w] with the half-pixel convention.
torch::Tensor ResizeBilinear(const torch::Tensor& input, int64_t height, int64_t width);

// Forward-backward consistency (the RGM paper's TartanAir-Sampled check):
// valid where |F(p) + B(p + F(p))|^2 < alpha1 (|F|^2 + |B(p+F)|^2) + alpha2.
// flow_fw, flow_bw: [B, 2, H, W]; returns [B, H, W] bool.
torch::Tensor ForwardBackwardMask(const torch::Tensor& flow_fw, const torch::Tensor& flow_bw,
                                  double alpha1 = 0.05, double alpha2 = 0.5);

// ForwardBackwardMask of one flow field and its reverse ([2, H, W] each,
// float32 on the CPU, contiguous) times the field's inside mask, in one pass
// over the pixels and as float 0/1 [H, W]: 1 where the check holds, p lies in
// the reference's top-left ref_width x ref_height and p + F(p) within
// [-0.5, tgt_width - 0.5] x [-0.5, tgt_height - 0.5]. Bilinear sampling as
// grid_sample's (zeros outside, pixel centres at the ends), so it differs from
// the tensor path only by rounding (tested).
torch::Tensor ForwardBackwardInsideMask(const torch::Tensor& flow_fw, const torch::Tensor& flow_bw, double alpha1,
                                        double alpha2, int64_t ref_width, int64_t ref_height, int64_t tgt_width,
                                        int64_t tgt_height);

}  // namespace rgm
