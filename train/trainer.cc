#include "train/trainer.h"

#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <future>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "network/precision.h"
#include "network/weights.h"
#include "synth/homography_pairs.h"
#include "train/loss.h"
#include "train/training_state.h"
#include "train/sources.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/plot.h"
#include "util/progress.h"
#include "util/threads.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

std::atomic<bool> g_stop_requested{false};
void OnSignal(int) { g_stop_requested = true; }

}  // namespace

torch::Tensor CertaintyTarget(const torch::Tensor& valid, const torch::Tensor& flow_error, double max_epe) {
  if (max_epe <= 0) return valid;
  return valid * flow_error.lt(max_epe).to(valid.dtype());
}

double ScheduledLearningRate(const TrainOptions& o, int step) {
  const int warm = std::max(1, static_cast<int>(o.warmup_fraction * o.max_steps));
  if (step < warm) return o.lr * (step + 1) / warm;
  const double t = std::min(1.0, static_cast<double>(step - warm) / std::max(1, o.max_steps - warm));
  const double lo = o.lr * o.min_lr_fraction;
  return lo + 0.5 * (o.lr - lo) * (1.0 + std::cos(M_PI * t));
}

const ChoiceTable<TrainingStage>& TrainingStageChoices() {
  static const ChoiceTable<TrainingStage> table = {{"matching", TrainingStage::kMatching},
                                                   {"uncertainty", TrainingStage::kUncertainty}};
  return table;
}

namespace {

// What a validation pass measures. The uncertainty stage also scores the
// head: binary cross-entropy against its training target, and how accurate
// the flow is where it says "certain" (certainty >= 0.5).
struct Validation {
  FlowMetrics flow;
  double bce = 0, certain_fraction = 0, certain_epe = 0, certain_pck3 = 0;
  double threshold = 0.5, threshold_f1 = 0;  // certainty with the best F1 against the target
};

// One training run of one stage: the network (from a checkpoint, given
// weights, or new), its optimizer over the stage's parameters, the data, the
// log. Run() steps to the end, validating and checkpointing on schedule.
class Trainer {
 public:
  explicit Trainer(const TrainOptions& o);
  void Run();

 private:
  void LoadNetwork();
  void SetUpParameters();
  void OpenLog();
  // The stage's loss on one batch and the flow it came with. Chosen once:
  // the matching loss over every prediction, or the head's cross-entropy
  // with the matcher frozen.
  std::pair<torch::Tensor, torch::Tensor> MatchingLoss(const FlowBatch& batch);
  std::pair<torch::Tensor, torch::Tensor> UncertaintyLoss(const FlowBatch& batch);
  Validation Validate();
  void Save(const std::string& reason);
  void WriteLogRow(double lr, double loss, const FlowMetrics& train, const Validation* val, double sec_per_step);

  const TrainOptions& o_;
  const std::string stage_name_;
  const bool matching_;
  const torch::Device device_;
  const std::string checkpoint_path_, log_path_;
  std::mt19937 rng_;             // the next batch is made from it
  std::mt19937 next_batch_rng_;  // the state the next step's batch is made from (stored in checkpoints)
  MatcherNet net_{nullptr};
  WeightsFile checkpoint_;       // when resuming
  int step_ = 0;
  bool bfloat16_ = false;
  NamedParams trained_;
  std::vector<torch::Tensor> params_;
  int64_t trained_count_ = 0;
  std::unique_ptr<torch::optim::AdamW> optimizer_;
  TrainingData data_;
  std::ofstream log_;
};

Trainer::Trainer(const TrainOptions& o)
    : o_(o),
      stage_name_(ChoiceName(TrainingStageChoices(), o.stage)),
      matching_(o.stage == TrainingStage::kMatching),
      device_(torch::cuda::is_available() ? torch::kCUDA : torch::kCPU),
      checkpoint_path_((fs::path(o.output_path) / "checkpoint.rgmw").string()),
      log_path_((fs::path(o.output_path) / "log.csv").string()),
      rng_(o.seed) {
  SetThreads(o.threads);
  fs::create_directories(o.output_path);
  torch::manual_seed(o.seed);
  LoadNetwork();
  SetUpParameters();
  data_ = MakeTrainingData(o);
  LOG_INFO << "stage " << stage_name_ << ", preset " << net_->options().preset << ", " << trained_count_
           << " trained parameters, device " << (device_.is_cuda() ? "CUDA" : "CPU") << ", "
           << torch::get_num_threads() << " threads, " << (bfloat16_ ? "bfloat16" : "float32")
           << (o.prefetch ? ", batches made ahead on their own thread" : "");
  LOG_INFO << "data: " << data_.train.front()->Name() << "; " << data_.validation.size() << " validation batches";
  OpenLog();
}

void Trainer::LoadNetwork() {
  if (o_.resume && fs::exists(checkpoint_path_)) {
    checkpoint_ = ReadWeightsFile(checkpoint_path_);
    if (checkpoint_.meta["train.stage"] != stage_name_) {
      RGM_USER_ERROR << checkpoint_path_ << ": checkpoint is of stage '" << checkpoint_.meta["train.stage"]
                     << "', not '" << stage_name_ << "'";
    }
    net_ = MatcherNetFromFile(checkpoint_, checkpoint_path_, "optim.");
    step_ = std::stoi(checkpoint_.meta["train.step"]);
    std::istringstream(checkpoint_.meta["train.rng"]) >> rng_;
    torch::manual_seed(o_.seed + step_);
    LOG_INFO << "resuming " << stage_name_ << " training at step " << step_ << " from " << checkpoint_path_;
  } else if (!o_.init_weights.empty()) {
    net_ = LoadMatcherNet(o_.init_weights);
    LOG_INFO << "starting from " << o_.init_weights;
  } else {
    if (!matching_) RGM_USER_ERROR << "the uncertainty stage needs --init_weights (a trained matcher)";
    net_ = MatcherNet(PresetOptions(o_.preset));
  }
  const int multiple = net_->options().SizeMultiple();
  CheckOption(o_.height % multiple == 0, "height", o_.height, "must be a multiple of the network's size multiple");
  CheckOption(o_.width % multiple == 0, "width", o_.width, "must be a multiple of the network's size multiple");
  net_->to(device_);
  bfloat16_ = UseBfloat16(o_.precision, device_.is_cuda());
  net_->matcher->set_bfloat16(bfloat16_);
}

void Trainer::SetUpParameters() {
  // Parameters trained in this stage; the others are frozen.
  for (auto& p : net_->named_parameters(true)) {
    const bool is_matcher = p.key().rfind("matcher.", 0) == 0;
    const bool train_it = matching_ ? is_matcher : !is_matcher;
    p.value().set_requires_grad(train_it);
    if (train_it) trained_.emplace_back(p.key(), p.value());
  }
  for (auto& [n, p] : trained_) {
    params_.push_back(p);
    trained_count_ += p.numel();
  }
  optimizer_ = std::make_unique<torch::optim::AdamW>(params_,
                                                     torch::optim::AdamWOptions(o_.lr).weight_decay(o_.weight_decay));
  if (!checkpoint_.tensors.empty()) LoadOptimizerState(*optimizer_, trained_, checkpoint_);
}

void Trainer::OpenLog() {
  log_.open(log_path_, std::ios::app);
  if (fs::file_size(log_path_) == 0) {
    log_ << (matching_ ? "step,lr,loss,epe,val_epe,val_pck1,val_pck3,val_pck5,sec_per_step\n"
                       : "step,lr,loss,epe,val_bce,val_certain_fraction,val_certain_epe,val_certain_pck3,"
                         "sec_per_step\n");
  }
}

std::pair<torch::Tensor, torch::Tensor> Trainer::MatchingLoss(const FlowBatch& batch) {
  auto out = net_->matcher->forward(batch.image0.to(device_), batch.image1.to(device_), net_->options().train_iters,
                                    true);
  return {SequenceLoss(out.flow_preds, batch.flow.to(device_), batch.valid.to(device_), o_.gamma), out.flow};
}

std::pair<torch::Tensor, torch::Tensor> Trainer::UncertaintyLoss(const FlowBatch& batch) {
  RGMOutput out;
  {
    torch::NoGradGuard no_grad;
    // The iterations matching will use: the head learns the errors of those flows.
    out = net_->matcher->forward(batch.image0.to(device_), batch.image1.to(device_), net_->options().eval_iters,
                                 false);
  }
  auto logits = net_->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref, out.feat_half_tgt, out.flow)
                    .squeeze(1);
  // Certain = seen in the target (P) and accurate.
  const auto target = CertaintyTarget(batch.visible.to(device_), (out.flow - batch.flow.to(device_)).pow(2).sum(1).sqrt(),
                                      o_.certainty_max_epe);
  return {torch::binary_cross_entropy_with_logits(logits, target), out.flow};
}

Validation Trainer::Validate() {
  torch::NoGradGuard no_grad;
  net_->eval();
  Validation v;
  FlowMetrics& total = v.flow;
  double certain = 0, certain_err = 0, certain_ok = 0, pixels = 0;
  std::vector<torch::Tensor> certainties, targets;
  for (const FlowBatch& b : data_.validation) {
    auto out = net_->matcher->forward(b.image0.to(device_), b.image1.to(device_), net_->options().eval_iters, false);
    // On the visible pixels (P): the figure stays comparable across sources
    // whose loss masks differ.
    Accumulate(&total, ComputeFlowMetrics(out.flow.cpu(), b.flow, b.visible));
    if (!matching_) {
      auto logits = net_->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref, out.feat_half_tgt,
                                               out.flow).squeeze(1).cpu();
      const auto certainty = torch::sigmoid(logits);
      const auto err = (out.flow.cpu() - b.flow).pow(2).sum(1).sqrt();
      const auto target = CertaintyTarget(b.visible, err, o_.certainty_max_epe);
      v.bce += torch::binary_cross_entropy_with_logits(logits, target).item<double>() / data_.validation.size();
      const auto seen = b.visible > 0.5;
      certainties.push_back(certainty.masked_select(seen));
      targets.push_back(target.masked_select(seen));
      const auto sure = (certainty >= 0.5).logical_and(seen);
      pixels += seen.sum().item<double>();
      certain += sure.sum().item<double>();
      certain_err += err.masked_select(sure).sum().item<double>();
      certain_ok += err.lt(3.0).logical_and(sure).sum().item<double>();
    }
  }
  net_->train();
  Normalise(&total);
  if (pixels > 0) v.certain_fraction = certain / pixels;
  if (!certainties.empty()) {
    // Calibration: the certainty from which pixels count as certain, chosen
    // by F1 against the target on these held-out pairs.
    const auto c = torch::cat(certainties), t = torch::cat(targets) > 0.5;
    const double positives = t.sum().item<double>();
    for (int k = 5; k <= 95; ++k) {
      const auto sure = c >= k / 100.0;
      const double tp = sure.logical_and(t).sum().item<double>(), called = sure.sum().item<double>();
      const double f1 = called + positives > 0 ? 2 * tp / (called + positives) : 0;
      if (f1 > v.threshold_f1) v.threshold_f1 = f1, v.threshold = k / 100.0;
    }
  }
  if (certain > 0) v.certain_epe = certain_err / certain, v.certain_pck3 = certain_ok / certain;
  return v;
}

void Trainer::Save(const std::string& reason) {
  const RGMOptions& net_options = net_->options();
  WeightsFile file;
  WriteOptionsMeta(net_options, &file.meta);
  file.meta["train.stage"] = stage_name_;
  file.meta["train.step"] = std::to_string(step_);
  file.meta["train.max_steps"] = std::to_string(o_.max_steps);
  file.meta["train.data"] = data_.train.front()->Name();
  std::ostringstream r;
  r << next_batch_rng_;
  file.meta["train.rng"] = r.str();
  file.tensors = StateOf(*net_);
  SaveOptimizerState(*optimizer_, trained_, file);
  WriteWeightsFile(checkpoint_path_, file);
  std::map<std::string, std::string> facts = {
      {"train.stage", stage_name_}, {"train.step", std::to_string(step_)}, {"train.data", data_.train.front()->Name()}};
  if (!matching_) {
    // The head's threshold travels with it (--Anchors/--Sampling.min_certainty default to it).
    const Validation v = Validate();
    facts["certainty.threshold"] = std::to_string(v.threshold);
    facts["certainty.max_epe"] = std::to_string(o_.certainty_max_epe);
    LOG_INFO << "certainty calibrated on the held-out pairs: certain from " << v.threshold << " (F1 "
             << v.threshold_f1 << " against 'visible"
             << (o_.certainty_max_epe > 0 ? " and flow error under " + std::to_string(o_.certainty_max_epe) + " px"
                                          : std::string())
             << "')";
  }
  SaveMatcherNet(net_, (fs::path(o_.output_path) / "model.rgmw").string(), false, facts);
  log_.flush();
  PlotCurves(ReadLog(log_path_), (fs::path(o_.output_path) / "loss.png").string(),
             "RGM " + net_options.preset + " " + stage_name_ + " training",
             matching_ ? "validation EPE (px)" : "validation BCE");
  LOG_INFO << "checkpoint at step " << step_ << " (" << reason << ") -> " << checkpoint_path_;
}

void Trainer::WriteLogRow(double lr, double loss, const FlowMetrics& m, const Validation* val, double sec) {
  log_ << step_ << "," << lr << "," << loss << "," << m.epe << ",";
  if (!val) log_ << ",,,";
  else if (matching_) log_ << val->flow.epe << "," << val->flow.pck1 << "," << val->flow.pck3 << "," << val->flow.pck5;
  else log_ << val->bce << "," << val->certain_fraction << "," << val->certain_epe << "," << val->certain_pck3;
  log_ << "," << sec << "\n";
  if (!val) return;
  const FlowMetrics& v = val->flow;
  if (matching_) {
    LOG_INFO << "step " << step_ << ": validation EPE " << v.epe << " px, PCK-1/3/5 " << 100 * v.pck1 << "/"
             << 100 * v.pck3 << "/" << 100 * v.pck5 << " %";
  } else {
    LOG_INFO << "step " << step_ << ": validation BCE " << val->bce << ", certain (>= 0.5) "
             << 100 * val->certain_fraction << " % of valid pixels, their EPE " << val->certain_epe << " px and PCK-3 "
             << 100 * val->certain_pck3 << " % (all valid pixels: EPE " << v.epe << " px, PCK-3 " << 100 * v.pck3
             << " %)";
  }
}

void Trainer::Run() {
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  const auto loss_of = matching_ ? &Trainer::MatchingLoss : &Trainer::UncertaintyLoss;

  // Batches: made from rng_ in order, the next one on its own thread while
  // a step runs (--prefetch). A checkpoint stores the random state from which
  // the next step's batch is made, so a resumed run sees the same batches.
  // Each sample is made from its own seed, drawn from rng_ in order: sample
  // i by data thread i % --data_threads, so a batch depends on the seed
  // state and the thread count alone, not on the threads' timing.
  next_batch_rng_ = rng_;
  const auto make_batch = [this](std::mt19937* r) {
    std::vector<uint32_t> seeds(o_.batch_size);
    for (auto& seed : seeds) seed = (*r)();
    std::vector<FlowSample> samples(o_.batch_size);
    const auto lane_samples = [&](size_t lane) {
      for (size_t i = lane; i < samples.size(); i += data_.train.size()) {
        std::mt19937 sample_rng(seeds[i]);
        samples[i] = data_.train[lane]->Sample(sample_rng);
      }
    };
    std::vector<std::future<void>> lanes;
    for (size_t lane = 1; lane < data_.train.size(); ++lane) lanes.push_back(std::async(std::launch::async, lane_samples, lane));
    lane_samples(0);
    for (auto& f : lanes) f.get();
    return ToBatch(samples);
  };
  std::future<FlowBatch> pending;
  const auto start_batch = [&]() {
    next_batch_rng_ = rng_;
    if (o_.prefetch) pending = std::async(std::launch::async, make_batch, &rng_);
  };
  const auto take_batch = [&]() {
    if (!o_.prefetch) return make_batch(&rng_);
    return pending.get();
  };
  double data_wait_seconds = 0;

  const int end_step = o_.stop_after > 0 ? std::min(o_.max_steps, step_ + o_.stop_after) : o_.max_steps;
  ProgressBar bar(stage_name_ + " training", o_.max_steps, "steps", step_);
  net_->train();
  Timer window;
  int window_steps = 0;
  start_batch();
  Timer run_clock;
  const auto out_of_time = [&]() { return o_.max_minutes > 0 && run_clock.ElapsedSeconds() >= 60 * o_.max_minutes; };
  while (step_ < end_step && !g_stop_requested && !out_of_time()) {
    Timer wait;
    FlowBatch batch = take_batch();
    data_wait_seconds += wait.ElapsedSeconds();
    if (step_ + 1 < end_step && !out_of_time()) start_batch();
    else next_batch_rng_ = rng_;  // no batch in flight: the state is the next batch's
    const double lr = ScheduledLearningRate(o_, step_);
    for (auto& group : optimizer_->param_groups()) static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);

    const auto [loss, final_flow] = (this->*loss_of)(batch);
    optimizer_->zero_grad();
    loss.backward();
    torch::nn::utils::clip_grad_norm_(params_, o_.clip_grad);
    optimizer_->step();
    ++step_;
    ++window_steps;

    const double loss_value = loss.item<double>();
    if (!std::isfinite(loss_value)) {
      RGM_USER_ERROR << "training diverged at step " << step_ << " (loss " << loss_value
                     << "); resume from the last checkpoint with a lower --lr";
    }
    const FlowMetrics m = ComputeFlowMetrics(final_flow.detach().cpu(), batch.flow, batch.visible);
    const bool do_val = o_.validate_every > 0 && (step_ % o_.validate_every == 0 || step_ == end_step);
    Validation val;
    if (do_val) val = Validate();
    WriteLogRow(lr, loss_value, m, do_val ? &val : nullptr, window.ElapsedSeconds() / window_steps);
    if (step_ % 20 == 0) {
      window.Restart();
      window_steps = 0;
    }
    char status[160];
    std::snprintf(status, sizeof(status), "loss %.3f epe %.2f lr %.1e", loss_value, m.epe, lr);
    bar.Advance(1, status);
    if (step_ % o_.checkpoint_every == 0) Save("interval");
  }
  bar.Finish();
  if (pending.valid()) pending.wait();
  LOG_INFO << "waited " << data_wait_seconds << " s for training batches in this run";
  Save(g_stop_requested ? "signal" : step_ < end_step ? "max_minutes" : "end");
}

}  // namespace

void TrainOptions::Check() const {
  CheckOption(max_steps >= 1, "max_steps", max_steps, "must be at least 1");
  CheckOption(stop_after >= 0, "stop_after", stop_after, "must not be negative (0: run to max_steps)");
  CheckOption(data_threads >= 1 && data_threads <= 256, "data_threads", data_threads, "must be 1 to 256");
  CheckOption(max_minutes >= 0, "max_minutes", max_minutes, "must not be negative (0: no limit)");
  CheckOption(batch_size >= 1, "batch_size", batch_size, "must be at least 1");
  CheckOption(height >= 64 && height % 8 == 0, "height", height, "must be a multiple of 8, at least 64");
  CheckOption(width >= 64 && width % 8 == 0, "width", width, "must be a multiple of 8, at least 64");
  CheckOption(lr > 0, "lr", lr, "must be positive");
  CheckOption(weight_decay >= 0, "weight_decay", weight_decay, "must not be negative");
  CheckOption(warmup_fraction >= 0 && warmup_fraction < 1, "warmup_fraction", warmup_fraction,
              "must be in [0, 1)");
  CheckOption(gamma > 0 && gamma <= 1, "gamma", gamma, "must be in (0, 1]");
  CheckOption(certainty_max_epe >= 0, "certainty_max_epe", certainty_max_epe, "must not be negative (0: P only)");
  CheckOption(checkpoint_every >= 1, "checkpoint_every", checkpoint_every, "must be at least 1");
  CheckOption(validate_every >= 0, "validate_every", validate_every, "must not be negative (0: never)");
  CheckOption(validation_pairs >= 1, "validation_pairs", validation_pairs, "must be at least 1");
  CheckOption(threads >= 0, "threads", threads, "must not be negative (0: all cores)");
  CheckOption(!output_path.empty(), "output_path", "''", "must name a folder");
}

int RunTraining(const TrainOptions& o) {
  o.Check();
  Trainer(o).Run();
  return 0;
}

}  // namespace rgm
