#include "train/loss.h"

#include <algorithm>
#include <cmath>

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

void Accumulate(FlowMetrics* total, const FlowMetrics& m) {
  total->epe += m.epe * m.count;
  total->pck1 += m.pck1 * m.count;
  total->pck3 += m.pck3 * m.count;
  total->pck5 += m.pck5 * m.count;
  total->count += m.count;
}

void Normalise(FlowMetrics* m) {
  if (m->count == 0) return;
  m->epe /= m->count;
  m->pck1 /= m->count;
  m->pck3 /= m->count;
  m->pck5 /= m->count;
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

CertaintyRanking RankByCertainty(std::vector<std::pair<float, float>> px, double threshold) {
  CertaintyRanking r;
  r.threshold = threshold;
  if (px.empty()) return r;
  std::sort(px.begin(), px.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  double certain = 0, certain_err = 0;
  for (const auto& [c, e] : px) {
    if (c >= threshold) certain += 1, certain_err += e;
  }
  r.certain_fraction = certain / px.size();
  r.certain_epe = certain > 0 ? certain_err / certain : std::nan("");
  const size_t quarter = std::max<size_t>(1, px.size() / 4);
  const float boundary = px[quarter - 1].first;
  double top_err = 0, top_ok = 0, tie_err = 0, tie_ok = 0;
  size_t above = 0, ties = 0;
  for (const auto& [c, e] : px) {
    if (c > boundary) ++above, top_err += e, top_ok += e < 3.0f;
    if (c == boundary) ++ties, tie_err += e, tie_ok += e < 3.0f;
  }
  const double share = static_cast<double>(quarter - above) / ties;
  r.top_quarter_epe = (top_err + share * tie_err) / quarter;
  r.top_quarter_pck3 = (top_ok + share * tie_ok) / quarter;
  return r;
}

}  // namespace rgm
