// The multi-scale L1 loss of RGM and flow metrics.
#pragma once

#include <torch/torch.h>

#include <utility>
#include <vector>

namespace rgm {

struct FlowMetrics {
  double epe = 0;    // mean end-point error over valid pixels
  double pck1 = 0;   // fraction of valid pixels with error < 1, 3, 5 px
  double pck3 = 0;
  double pck5 = 0;
  int64_t count = 0;  // valid pixels
};

// sum_i gamma^(N-1-i) * mean over valid pixels of |pred_i - gt|_1, where
// valid also excludes |gt| >= max_flow. preds: N x [B, 2, H, W];
// gt: [B, 2, H, W]; valid: [B, H, W].
torch::Tensor SequenceLoss(const std::vector<torch::Tensor>& preds, const torch::Tensor& gt,
                           const torch::Tensor& valid, double gamma = 0.9, double max_flow = 400.0);

FlowMetrics ComputeFlowMetrics(const torch::Tensor& pred, const torch::Tensor& gt, const torch::Tensor& valid);

// Metrics over several pairs weighted by their valid pixels: Accumulate
// each pair's into a zeroed total, then Normalise the total once.
void Accumulate(FlowMetrics* total, const FlowMetrics& m);
void Normalise(FlowMetrics* total);

// How well a certainty ranks the flow, from (certainty, end-point error) per
// valid pixel: the share it calls certain (>= `threshold`: 0.5, or the
// model's calibrated threshold) and their mean error, and
// the mean error and PCK-3 of the most certain quarter. Pixels tied at the
// quarter's boundary (a binary mask is all ties) count with their group's
// mean, the expectation of a random pick among them.
struct CertaintyRanking {
  double threshold = 0.5;  // certain from
  double certain_fraction = 0;
  double certain_epe = 0;  // NaN when no pixel is certain
  double top_quarter_epe = 0;
  double top_quarter_pck3 = 0;
};
CertaintyRanking RankByCertainty(std::vector<std::pair<float, float>> certainty_error, double threshold = 0.5);

}  // namespace rgm
