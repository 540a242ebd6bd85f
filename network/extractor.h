// The feature pyramid: a residual CNN (as RAFT's encoder, instance norm) with
// outputs at 1/2, 1/4 and 1/8 of the input, each projected to the matching
// width of its scale.
#pragma once

#include <torch/torch.h>

#include "network/options.h"

namespace rgm {

class ResidualBlockImpl : public torch::nn::Module {
 public:
  ResidualBlockImpl(int in_dim, int out_dim, int stride);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr}, down_{nullptr};
  torch::nn::InstanceNorm2d norm1_{nullptr}, norm2_{nullptr}, norm3_{nullptr};
};
TORCH_MODULE(ResidualBlock);

struct FeaturePyramidOutput {
  torch::Tensor f8;  // [B, D8, H/8, W/8]
  torch::Tensor f4;  // [B, D4, H/4, W/4]
  torch::Tensor f2;  // [B, D2, H/2, W/2]
  // The 1/8 transformer's first self-attention of each image
  // (FeatureTransformer::FirstSelfAttention), [B, H/8 * W/8, D8]: what of the
  // transformer depends on one image alone. Set by RGM::Features(); undefined
  // from the pyramid alone.
  torch::Tensor first8;
};

class FeaturePyramidImpl : public torch::nn::Module {
 public:
  explicit FeaturePyramidImpl(const RGMOptions& options);
  // image: [B, 3, H, W], normalised; H and W divisible by 8.
  FeaturePyramidOutput forward(const torch::Tensor& image);

 private:
  torch::nn::Conv2d stem_{nullptr};
  torch::nn::InstanceNorm2d stem_norm_{nullptr};
  ResidualBlock layer2_{nullptr}, layer4a_{nullptr}, layer4b_{nullptr}, layer8a_{nullptr},
      layer8b_{nullptr};
  torch::nn::Conv2d out2_{nullptr}, out4_{nullptr}, out8_{nullptr};
};
TORCH_MODULE(FeaturePyramid);

}  // namespace rgm
