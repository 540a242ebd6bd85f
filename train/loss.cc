#include "train/loss.h"

namespace rgm {

torch::Tensor SequenceLoss(const std::vector<torch::Tensor>& preds, const torch::Tensor& gt,
                           const torch::Tensor& valid, double gamma, double max_flow) {
  TORCH_CHECK(!preds.empty(), "SequenceLoss: no predictions");
  auto mask = (valid > 0.5) & (gt.pow(2).sum(1).sqrt() < max_flow);  // [B, H, W]
  auto m = mask.to(gt.dtype()).unsqueeze(1);
  auto denom = m.sum().clamp_min(1.0) * 2.0;
  torch::Tensor loss = torch::zeros({}, gt.options());
  const int n = static_cast<int>(preds.size());
  for (int i = 0; i < n; ++i) {
    const double weight = std::pow(gamma, n - 1 - i);
    loss = loss + weight * ((preds[i] - gt).abs() * m).sum() / denom;
  }
  return loss;
}

FlowMetrics ComputeFlowMetrics(const torch::Tensor& pred, const torch::Tensor& gt, const torch::Tensor& valid) {
  torch::NoGradGuard no_grad;
  auto err = (pred - gt).pow(2).sum(1).sqrt();  // [B, H, W]
  auto mask = valid > 0.5;
  FlowMetrics m;
  m.count = mask.sum().item<int64_t>();
  if (m.count == 0) return m;
  auto e = err.masked_select(mask);
  m.epe = e.mean().item<double>();
  m.pck1 = (e < 1.0).to(torch::kFloat64).mean().item<double>();
  m.pck3 = (e < 3.0).to(torch::kFloat64).mean().item<double>();
  m.pck5 = (e < 5.0).to(torch::kFloat64).mean().item<double>();
  return m;
}

}  // namespace rgm
