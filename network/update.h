// The refinement step of one scale, as RAFT's update block: a motion encoder
// of (correlation, flow), a convolutional GRU over [context, motion], and a
// head predicting the flow increment. The 1/2 scale also predicts the masks
// of the learned convex upsampling to full resolution.
#pragma once

#include <torch/torch.h>

namespace rgm {

class MotionEncoderImpl : public torch::nn::Module {
 public:
  MotionEncoderImpl(int corr_channels, int motion_dim);
  // corr: [B, K, H, W], flow: [B, 2, H, W] -> [B, motion_dim, H, W]
  // (the last two channels are the flow itself).
  torch::Tensor forward(const torch::Tensor& corr, const torch::Tensor& flow);

 private:
  torch::nn::Conv2d convc1_{nullptr}, convf1_{nullptr}, convf2_{nullptr}, conv_{nullptr};
};
TORCH_MODULE(MotionEncoder);

class ConvGRUImpl : public torch::nn::Module {
 public:
  ConvGRUImpl(int hidden_dim, int input_dim, int gate_kernel);
  // h: [B, Hd, H, W], x: [B, Id, H, W] -> new h.
  torch::Tensor forward(const torch::Tensor& h, const torch::Tensor& x);

 private:
  torch::nn::Conv2d convzr_{nullptr}, convq_{nullptr};
  int hidden_dim_;
};
TORCH_MODULE(ConvGRU);

class UpdateBlockImpl : public torch::nn::Module {
 public:
  UpdateBlockImpl(int corr_channels, int hidden_dim, int context_dim, int motion_dim, int gate_kernel,
                  int head_dim, bool with_mask);
  struct Output {
    torch::Tensor hidden;  // [B, Hd, H, W]
    torch::Tensor delta;   // [B, 2, H, W]
    torch::Tensor mask;    // [B, 9*4, H, W] or undefined
  };
  Output forward(const torch::Tensor& hidden, const torch::Tensor& context, const torch::Tensor& corr,
                 const torch::Tensor& flow);

 private:
  MotionEncoder encoder_{nullptr};
  ConvGRU gru_{nullptr};
  torch::nn::Sequential flow_head_{nullptr}, mask_head_{nullptr};
};
TORCH_MODULE(UpdateBlock);

// RAFT's convex upsampling by 2: every full-resolution pixel is a softmax-
// weighted combination of the 3x3 coarse neighbours. flow: [B, 2, H, W],
// mask: [B, 9*4, H, W] -> [B, 2, 2H, 2W]. Without autograd on CPU, one pass
// over the coarse pixels (AVX2 where the CPU has it).
torch::Tensor ConvexUpsample2(const torch::Tensor& flow, const torch::Tensor& mask);

}  // namespace rgm
