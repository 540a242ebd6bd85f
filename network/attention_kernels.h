// The attention's softmax on CPU without autograd (network/transformer.cc):
// each row in one pass over memory, in float arithmetic, masked in the same
// pass for shifted windows. Tested against LibTorch's masked_fill + softmax
// (tests/matcher/network_test.cc).
#pragma once

#include <torch/torch.h>

namespace rgm {

// Softmax over the last dimension of `scores` [..., N] (float32 or bfloat16,
// contiguous, CPU), in place: every row's maximum, exponentials and sum in
// float32, the result rounded once to the tensor's type. With `labels`
// ([K, N] int8: the region of each token in each of K windows), the rows of
// scores [B*K, N, N] belong to window (row / N) % K, token row % N, and each
// row's scores towards tokens of another region are taken as `masked_score`
// first (Swin's and GMFlow's shifted-window mask).
void SoftmaxRowsInPlaceCpu(torch::Tensor& scores, const torch::Tensor& labels = {}, float masked_score = -100.0f);

}  // namespace rgm
