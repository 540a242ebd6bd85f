// What `rgm train` is told: the stage, the network, the schedule, the data.
#pragma once

#include <string>
#include <vector>

#include "network/precision.h"
#include "util/options.h"

namespace rgm {

// The two decoupled stages: the matching network, then the uncertainty
// head with the matcher frozen.
enum class TrainingStage { kMatching, kUncertainty };
const ChoiceTable<TrainingStage>& TrainingStageChoices();

struct TrainOptions {
  TrainingStage stage = TrainingStage::kMatching;
  std::string preset = "small";        // network preset for a new run
  std::string output_path = "train_out";  // folder: checkpoint, log.csv, loss.png, model.rgmw
  std::string init_weights;            // start from these weights (e.g. the matching stage's)
  bool resume = false;                 // continue from output_path/checkpoint.rgmw
  int max_steps = 20000;               // length of the schedule
  int stop_after = 0;                  // leave after this many steps in this run (0 = run to the end)
  int batch_size = 4;
  int height = 256;                    // training crop
  int width = 320;
  double lr = 4e-4;
  double weight_decay = 1e-4;
  double warmup_fraction = 0.05;
  double min_lr_fraction = 0.02;
  double gamma = 0.9;                  // loss weight decay over predictions
  double clip_grad = 1.0;
  // Uncertainty stage: also count as wrong pixels whose flow error exceeds
  // this many pixels (0: the target is P alone, as the paper).
  double certainty_max_epe = 0.0;
  int checkpoint_every = 200;          // steps
  int validate_every = 500;            // steps (0: never)
  int validation_pairs = 16;
  int seed = 1234;
  int threads = 0;                     // 0: all cores
  // bfloat16: CPU autocast for forward and backward (the convolutions,
  // linear layers and attention; network/precision.h).
  Precision precision = Precision::kFloat32;
  bool prefetch = true;                // make the next batch on its own thread during the step
  int data_threads = 1;                // threads making a batch's samples, each with its own sources
  double max_minutes = 0;              // leave, with a checkpoint, after this many minutes in this run (0: no limit)
  // Data: comma-separated source=weight list, e.g. "homography=1,scenes=1".
  std::string data = "homography=1";
  std::vector<std::string> photo_folders;  // empty: the installed defaults

  // The values a user can get wrong, each naming its flag (a UserError);
  // `rgm train` runs it right after parsing, RunTraining again.
  void Check() const;
};

}  // namespace rgm
