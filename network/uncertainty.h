// The decoupled uncertainty head of RGM: the target image and the 1/2-scale
// target features (upsampled to full resolution) are warped by the final
// flow; their absolute differences to the reference go through a shallow CNN
// that predicts a certainty per pixel. When the image is twice the feature
// size (always, inside the network) the CNN runs at 1/2 scale: image terms
// averaged over 2x2 pixels, features compared at 1/2 scale where the 2x2-
// averaged flow takes them, logits upsampled bilinearly. Trained with the
// matcher frozen.
#pragma once

#include <torch/torch.h>

namespace rgm {

class UncertaintyHeadImpl : public torch::nn::Module {
 public:
  UncertaintyHeadImpl(int feature_dim, int hidden_dim);

  // image_ref, image_tgt: [B, 3, H, W] in [0, 1]; feat_ref, feat_tgt:
  // [B, D, H/2, W/2]; flow: [B, 2, H, W]. Returns logits [B, 1, H, W]
  // (certainty = sigmoid(logits)).
  torch::Tensor forward(const torch::Tensor& image_ref, const torch::Tensor& image_tgt,
                        const torch::Tensor& feat_ref, const torch::Tensor& feat_tgt,
                        const torch::Tensor& flow);

 private:
  int feature_dim_;
  torch::nn::Sequential net_{nullptr};
};
TORCH_MODULE(UncertaintyHead);

}  // namespace rgm
