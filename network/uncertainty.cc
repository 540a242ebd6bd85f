#include "network/uncertainty.h"

#include "network/geometry.h"

namespace nn = torch::nn;

namespace rgm {

UncertaintyHeadImpl::UncertaintyHeadImpl(int feature_dim, int hidden_dim) : feature_dim_(feature_dim) {
  // Inputs: |I_r - W(I_t)| (3), |F_r - W(F_t)| (D), and whether the warped
  // position falls inside the target (1).
  const int in = 3 + feature_dim + 1;
  net_ = register_module(
      "net", nn::Sequential(nn::Conv2d(nn::Conv2dOptions(in, hidden_dim, 1)), nn::ReLU(),
                            nn::Conv2d(nn::Conv2dOptions(hidden_dim, hidden_dim, 3).padding(1)), nn::ReLU(),
                            nn::Conv2d(nn::Conv2dOptions(hidden_dim, hidden_dim, 3).padding(1)), nn::ReLU(),
                            nn::Conv2d(nn::Conv2dOptions(hidden_dim, 1, 3).padding(1))));
}

torch::Tensor UncertaintyHeadImpl::forward(const torch::Tensor& image_ref, const torch::Tensor& image_tgt,
                                           const torch::Tensor& feat_ref, const torch::Tensor& feat_tgt,
                                           const torch::Tensor& flow) {
  TORCH_CHECK(feat_ref.size(1) == feature_dim_, "UncertaintyHead: expected ", feature_dim_, "-d features");
  const int64_t h = image_ref.size(2), w = image_ref.size(3);
  TORCH_CHECK(flow.size(2) == h && flow.size(3) == w, "UncertaintyHead: flow must be full resolution");
  const int64_t b = flow.size(0);
  auto grid = CoordsGrid(b, h, w, flow.options()) + flow;
  auto d_img = (image_ref - BilinearSample(image_tgt, grid)).abs();
  auto x = grid.select(1, 0), y = grid.select(1, 1);
  auto inside = ((x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)).to(flow.dtype()).unsqueeze(1);
  if (h % 2 == 0 && w % 2 == 0 && feat_ref.size(2) * 2 == h && feat_ref.size(3) * 2 == w) {
    // At 1/2 scale: the image terms averaged over 2x2 pixels, the features
    // compared where the 2x2-averaged flow takes them, the logits upsampled.
    // Full-resolution copies of the features cost more than the whole CNN
    // (20 % of a pair's time, mostly page faults on 50 MB temporaries).
    auto pooled = torch::avg_pool2d(torch::cat({d_img, inside}, 1), 2);
    auto grid_half = CoordsGrid(b, h / 2, w / 2, flow.options()) + 0.5 * torch::avg_pool2d(flow, 2);
    auto d_feat = (feat_ref - BilinearSample(feat_tgt, grid_half)).abs();
    auto logits = net_->forward(torch::cat({pooled.slice(1, 0, 3), d_feat, pooled.slice(1, 3, 4)}, 1));
    return ResizeBilinear(logits, h, w);
  }
  auto fr = ResizeBilinear(feat_ref, h, w), ft = ResizeBilinear(feat_tgt, h, w);
  auto d_feat = (fr - BilinearSample(ft, grid)).abs();
  return net_->forward(torch::cat({d_img, d_feat, inside}, 1));
}

}  // namespace rgm
