#include "matcher/geometry.h"

namespace F = torch::nn::functional;

namespace rgm {

torch::Tensor CoordsGrid(int64_t batch, int64_t height, int64_t width,
                         const torch::TensorOptions& options) {
  auto ys = torch::arange(height, options);
  auto xs = torch::arange(width, options);
  auto grid = torch::meshgrid({ys, xs}, "ij");
  auto coords = torch::stack({grid[1], grid[0]}, 0);  // [2, H, W]
  return coords.unsqueeze(0).expand({batch, 2, height, width}).contiguous();
}

torch::Tensor BilinearSample(const torch::Tensor& input, const torch::Tensor& coords) {
  TORCH_CHECK(input.dim() == 4 && coords.dim() == 4 && coords.size(1) == 2,
              "BilinearSample: expected [B,C,H,W] and [B,2,h,w]");
  const int64_t h = input.size(2), w = input.size(3);
  auto x = coords.select(1, 0) * (2.0 / std::max<int64_t>(w - 1, 1)) - 1.0;
  auto y = coords.select(1, 1) * (2.0 / std::max<int64_t>(h - 1, 1)) - 1.0;
  auto grid = torch::stack({x, y}, -1);  // [B, h, w, 2]
  return F::grid_sample(input, grid,
                        F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true));
}

torch::Tensor Warp(const torch::Tensor& target, const torch::Tensor& flow) {
  auto grid = CoordsGrid(flow.size(0), flow.size(2), flow.size(3), flow.options());
  return BilinearSample(target, grid + flow);
}

torch::Tensor ResizeBilinear(const torch::Tensor& input, int64_t height, int64_t width) {
  if (input.size(2) == height && input.size(3) == width) return input;
  return F::interpolate(input, F::InterpolateFuncOptions()
                                   .size(std::vector<int64_t>{height, width})
                                   .mode(torch::kBilinear)
                                   .align_corners(false));
}

torch::Tensor ResizeFlow(const torch::Tensor& flow, int64_t height, int64_t width) {
  const double sx = static_cast<double>(width) / flow.size(3);
  const double sy = static_cast<double>(height) / flow.size(2);
  auto resized = ResizeBilinear(flow, height, width);
  if (sx == 1.0 && sy == 1.0) return resized;
  auto scale = torch::tensor({sx, sy}, flow.options()).view({1, 2, 1, 1});
  return resized * scale;
}

torch::Tensor ForwardBackwardMask(const torch::Tensor& flow_fw, const torch::Tensor& flow_bw,
                                  double alpha1, double alpha2) {
  auto bw_at_fw = Warp(flow_bw, flow_fw);  // B(p + F(p))
  auto sum = (flow_fw + bw_at_fw).pow(2).sum(1);
  auto mag = flow_fw.pow(2).sum(1) + bw_at_fw.pow(2).sum(1);
  return sum < alpha1 * mag + alpha2;
}

}  // namespace rgm
