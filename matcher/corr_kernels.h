// The two CPU kernels behind corr.h, each a hand-written autograd function
// (forward and backward) for float32 tensors on the CPU; corr.cc chooses
// them and falls back to LibTorch's operators elsewhere. Tested against
// those references (tests/matcher).
#pragma once

#include <torch/torch.h>

namespace rgm {

// The number of offsets dx with ||dx||_1 <= radius (the local correlation's channels).
inline int L1BallSize(int radius) { return 2 * radius * radius + 2 * radius + 1; }

// The dot product of two float vectors of length n (the kernels' inner loop).
inline float Dot(const float* a, const float* b, int64_t n) {
  float s = 0.f;
  for (int64_t i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}

// Bilinear lookup of a (2r+1)^2 window in one correlation map per query:
// map [N, h, w], centre [N, 2] (x, y) -> [N, (2r+1)^2], ordered (dy, dx)
// row-major, zero outside the map (grid_sample's zeros padding).
torch::Tensor WindowLookupCpu(const torch::Tensor& map, const torch::Tensor& centre, int64_t radius);

// Local correlation over the L1 ball (corr.h's LocalCorrelation) on CPU.
torch::Tensor LocalCorrelationCpu(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, const torch::Tensor& coords,
                                  int radius);

}  // namespace rgm
