#include "network/geometry.h"

#include <ATen/Parallel.h>

#include <cmath>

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

torch::Tensor ForwardBackwardInsideMask(const torch::Tensor& flow_fw, const torch::Tensor& flow_bw, double alpha1,
                                        double alpha2, int64_t ref_width, int64_t ref_height, int64_t tgt_width,
                                        int64_t tgt_height) {
  TORCH_CHECK(flow_fw.dim() == 3 && flow_fw.size(0) == 2 && flow_fw.sizes() == flow_bw.sizes() &&
                  flow_fw.scalar_type() == torch::kFloat32 && flow_bw.scalar_type() == torch::kFloat32 &&
                  flow_fw.device().is_cpu() && flow_bw.device().is_cpu(),
              "ForwardBackwardInsideMask: expected two float32 CPU flows [2, H, W]");
  const torch::Tensor fw = flow_fw.contiguous(), bw = flow_bw.contiguous();
  const int64_t h = fw.size(1), w = fw.size(2), n = h * w;
  torch::Tensor out = torch::empty({h, w}, fw.options());
  const float* fx = fw.data_ptr<float>();
  const float* fy = fx + n;
  const float* bx = bw.data_ptr<float>();
  const float* by = bx + n;
  float* o = out.data_ptr<float>();
  const float a1 = static_cast<float>(alpha1), a2 = static_cast<float>(alpha2);
  const float x_hi = static_cast<float>(tgt_width) - 0.5f, y_hi = static_cast<float>(tgt_height) - 0.5f;
  at::parallel_for(0, h, 16, [&](int64_t begin, int64_t end) {
    for (int64_t y = begin; y < end; ++y) {
      for (int64_t x = 0; x < w; ++x) {
        const int64_t k = y * w + x;
        const float u = fx[k], v = fy[k];
        const float qx = static_cast<float>(x) + u, qy = static_cast<float>(y) + v;
        if (x >= ref_width || y >= ref_height || !(qx >= -0.5f && qx <= x_hi && qy >= -0.5f && qy <= y_hi)) {
          o[k] = 0.0f;
          continue;
        }
        // B(p + F(p)): bilinear, corners outside the field count as zero.
        const float x0f = std::floor(qx), y0f = std::floor(qy);
        const int64_t x0 = static_cast<int64_t>(x0f), y0 = static_cast<int64_t>(y0f);
        const float ax = qx - x0f, ay = qy - y0f;
        float sx = 0.0f, sy = 0.0f;
        for (int dy = 0; dy <= 1; ++dy) {
          const int64_t yy = y0 + dy;
          if (yy < 0 || yy >= h) continue;
          const float wy = dy ? ay : 1.0f - ay;
          for (int dx = 0; dx <= 1; ++dx) {
            const int64_t xx = x0 + dx;
            if (xx < 0 || xx >= w) continue;
            const float wgt = (dx ? ax : 1.0f - ax) * wy;
            sx += wgt * bx[yy * w + xx];
            sy += wgt * by[yy * w + xx];
          }
        }
        const float ex = u + sx, ey = v + sy;
        const float sum = ex * ex + ey * ey;
        const float mag = (u * u + v * v) + (sx * sx + sy * sy);
        o[k] = sum < a1 * mag + a2 ? 1.0f : 0.0f;
      }
    }
  });
  return out;
}

}  // namespace rgm
