// The training sources named by `rgm train --data`, and the held-out
// validation batches.
#pragma once

#include <memory>
#include <vector>

#include "train/datasets.h"
#include "train/train_options.h"

namespace rgm {

struct TrainingData {
  // Training pairs: one source per data thread (--data_threads), alike but
  // each with its own state (a rendered scene serves several pairs).
  std::vector<std::shared_ptr<MixedSource>> train;
  std::vector<FlowBatch> validation;  // fixed, from held-out photos and seeds
};

TrainingData MakeTrainingData(const TrainOptions& options);

}  // namespace rgm
