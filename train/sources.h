// The training sources named by `rgm train --data`, and the held-out
// validation batches.
#pragma once

#include <memory>
#include <vector>

#include "train/datasets.h"
#include "train/train_options.h"

namespace rgm {

struct TrainingData {
  std::shared_ptr<MixedSource> train;
  std::vector<FlowBatch> validation;  // fixed, from held-out photos and seeds
};

TrainingData MakeTrainingData(const TrainOptions& options);

}  // namespace rgm
