#include "matcher/update.h"

namespace nn = torch::nn;
namespace F = torch::nn::functional;

namespace rgm {
namespace {
nn::Conv2d Conv(int in, int out, int k) { return nn::Conv2d(nn::Conv2dOptions(in, out, k).padding(k / 2)); }
}  // namespace

MotionEncoderImpl::MotionEncoderImpl(int corr_channels, int motion_dim) {
  const int cc = motion_dim, cf = motion_dim / 2;
  convc1_ = register_module("convc1", Conv(corr_channels, cc, 1));
  convf1_ = register_module("convf1", Conv(2, cf, 7));
  convf2_ = register_module("convf2", Conv(cf, cf / 2 > 0 ? cf / 2 : 1, 3));
  conv_ = register_module("conv", Conv(cc + (cf / 2 > 0 ? cf / 2 : 1), motion_dim - 2, 3));
}

torch::Tensor MotionEncoderImpl::forward(const torch::Tensor& corr, const torch::Tensor& flow) {
  auto c = torch::relu(convc1_(corr));
  auto f = torch::relu(convf2_(torch::relu(convf1_(flow))));
  auto m = torch::relu(conv_(torch::cat({c, f}, 1)));
  // The flow in the convolutions' type: the next convolution casts it so
  // anyway, and a concatenation of mixed types takes a slow copy.
  return torch::cat({m, flow.to(m.scalar_type())}, 1);
}

ConvGRUImpl::ConvGRUImpl(int hidden_dim, int input_dim, int gate_kernel) : hidden_dim_(hidden_dim) {
  convzr_ = register_module("convzr", Conv(hidden_dim + input_dim, 2 * hidden_dim, gate_kernel));
  convq_ = register_module("convq", Conv(hidden_dim + input_dim, hidden_dim, 3));
}

torch::Tensor ConvGRUImpl::forward(const torch::Tensor& h, const torch::Tensor& x) {
  auto zr = torch::sigmoid(convzr_(torch::cat({h, x}, 1)));
  auto z = zr.slice(1, 0, hidden_dim_), r = zr.slice(1, hidden_dim_);
  auto q = torch::tanh(convq_(torch::cat({r * h, x}, 1)));
  return (1 - z) * h + z * q;
}

UpdateBlockImpl::UpdateBlockImpl(int corr_channels, int hidden_dim, int context_dim, int motion_dim,
                                 int gate_kernel, int head, bool with_mask) {
  encoder_ = register_module("encoder", MotionEncoder(corr_channels, motion_dim));
  gru_ = register_module("gru", ConvGRU(hidden_dim, context_dim + motion_dim, gate_kernel));
  flow_head_ = register_module("flow_head", nn::Sequential(Conv(hidden_dim, head, 3), nn::ReLU(), Conv(head, 2, 3)));
  if (with_mask) {
    mask_head_ = register_module("mask_head",
                                 nn::Sequential(Conv(hidden_dim, head, 3), nn::ReLU(), Conv(head, 9 * 4, 1)));
  }
}

UpdateBlockImpl::Output UpdateBlockImpl::forward(const torch::Tensor& hidden, const torch::Tensor& context,
                                                 const torch::Tensor& corr, const torch::Tensor& flow) {
  auto motion = encoder_(corr, flow);
  Output out;
  out.hidden = gru_(hidden, torch::cat({context, motion}, 1));
  out.delta = flow_head_->forward(out.hidden);
  if (mask_head_) out.mask = 0.25 * mask_head_->forward(out.hidden);  // RAFT's gradient scaling
  return out;
}

torch::Tensor ConvexUpsample2(const torch::Tensor& flow, const torch::Tensor& mask) {
  const int64_t b = flow.size(0), h = flow.size(2), w = flow.size(3);
  auto m = torch::softmax(mask.view({b, 1, 9, 2, 2, h, w}), 2);
  auto patches = F::unfold(2.0 * flow, F::UnfoldFuncOptions({3, 3}).padding(1));  // [B, 2*9, H*W]
  patches = patches.view({b, 2, 9, 1, 1, h, w});
  auto up = (m * patches).sum(2);                 // [B, 2, 2, 2, H, W]
  up = up.permute({0, 1, 4, 2, 5, 3});            // [B, 2, H, 2, W, 2]
  return up.reshape({b, 2, 2 * h, 2 * w});
}

}  // namespace rgm
