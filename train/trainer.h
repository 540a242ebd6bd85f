// `rgm train`: the two decoupled stages of RGM.
//   matching:    the matching network, multi-scale L1 loss, AdamW + cosine.
//   uncertainty: the uncertainty head with the matcher frozen, binary
//                cross-entropy against the valid mask P.
// Checkpoints at intervals and on SIGINT/SIGTERM; --resume continues with the
// same step, optimizer state, schedule and random state.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "network/precision.h"
#include "util/options.h"
#include "network/options.h"
#include "train/datasets.h"
#include "train/train_options.h"

namespace rgm {


// Runs training; returns the process exit code.
int RunTraining(const TrainOptions& options);

// The learning rate at `step` of the schedule (linear warm-up, cosine decay).
double ScheduledLearningRate(const TrainOptions& options, int step);

// The uncertainty head's target: the valid mask P, and with max_epe > 0 also
// 0 where the frozen matcher's flow is off by max_epe pixels or more.
torch::Tensor CertaintyTarget(const torch::Tensor& valid, const torch::Tensor& flow_error, double max_epe);

}  // namespace rgm
