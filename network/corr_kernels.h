// The two CPU kernels behind corr.h, each a hand-written autograd function
// (forward and backward) for float32 tensors on the CPU; corr.cc chooses
// them and falls back to LibTorch's operators elsewhere. Tested against
// those references (tests/matcher).
#pragma once

#include <torch/torch.h>

namespace rgm {

// The number of offsets dx with ||dx||_1 <= radius (the local correlation's channels).
inline int L1BallSize(int radius) { return 2 * radius * radius + 2 * radius + 1; }

// The dot product of two float vectors of length n (the kernels' inner
// loop), in eight running sums so that the compiler can keep them in vector
// registers (one sum in order cannot be vectorised without -ffast-math).
inline float Dot(const float* a, const float* b, int64_t n) {
  float s[8] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
  int64_t i = 0;
  for (; i + 8 <= n; i += 8) {
    for (int j = 0; j < 8; ++j) s[j] += a[i + j] * b[i + j];
  }
  float t = ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
  for (; i < n; ++i) t += a[i] * b[i];
  return t;
}

// Bilinear lookup of a (2r+1)^2 window in one correlation map per query:
// map [N, h, w], centre [N, 2] (x, y) -> [N, (2r+1)^2], ordered (dy, dx)
// row-major, zero outside the map (grid_sample's zeros padding).
torch::Tensor WindowLookupCpu(const torch::Tensor& map, const torch::Tensor& centre, int64_t radius);

// Local correlation over the L1 ball (corr.h's LocalCorrelation) on CPU.
torch::Tensor LocalCorrelationCpu(const torch::Tensor& f_ref, const torch::Tensor& f_tgt, const torch::Tensor& coords,
                                  int radius);

// Global matching's flow (corr.h's GlobalMatchingFlow) from a volume [B, N, N]
// (float32 or bfloat16, contiguous, N = h * w) on CPU, without autograd:
// each row's softmax and expected position in one pass over the row (AVX2
// where the CPU has it), never the [N, N] probabilities. [B, 2, h, w].
torch::Tensor GlobalMatchingFlowCpu(const torch::Tensor& corr, int64_t h, int64_t w);

}  // namespace rgm
