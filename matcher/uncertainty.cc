#include "matcher/uncertainty.h"

#include "matcher/geometry.h"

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
  auto grid = CoordsGrid(flow.size(0), h, w, flow.options()) + flow;
  auto fr = ResizeBilinear(feat_ref, h, w), ft = ResizeBilinear(feat_tgt, h, w);
  auto d_img = (image_ref - BilinearSample(image_tgt, grid)).abs();
  auto d_feat = (fr - BilinearSample(ft, grid)).abs();
  auto x = grid.select(1, 0), y = grid.select(1, 1);
  auto inside = ((x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)).to(flow.dtype()).unsqueeze(1);
  return net_->forward(torch::cat({d_img, d_feat, inside}, 1));
}

}  // namespace rgm
