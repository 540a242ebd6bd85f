// The training run's state beside its weights: the optimizer's moments in
// the checkpoint file, and the CSV log with its loss curves.
#pragma once

#include <torch/torch.h>

#include <string>
#include <utility>
#include <vector>

#include "network/weights.h"

namespace rgm {

using NamedParams = std::vector<std::pair<std::string, torch::Tensor>>;

void SaveOptimizerState(torch::optim::AdamW& opt, const NamedParams& params, WeightsFile& file);

void LoadOptimizerState(torch::optim::AdamW& opt, const NamedParams& params, const WeightsFile& file);

// One row of the training log (log.csv).
struct LogRow {
  int step;
  double lr, loss, epe, val_epe;
};

// A PNG of the training loss (smoothed) and validation EPE, log scale.
void PlotCurves(const std::vector<LogRow>& rows, const std::string& path, const std::string& title,
                const std::string& val_label);

// The rows of a training log (its header skipped).
std::vector<LogRow> ReadLog(const std::string& path);

}  // namespace rgm
