#include "train/trainer.h"

#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <future>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "matcher/precision.h"
#include "matcher/weights.h"
#include "synth/homography_pairs.h"
#include "train/loss.h"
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

// Key of a parameter in the optimizer's state map, whatever its key type is in
// this LibTorch version (std::string in 1.x, void* in later ones).
template <typename Map>
typename Map::key_type StateKey(const Map&, const torch::Tensor& p) {
  using Key = typename Map::key_type;
  if constexpr (std::is_same_v<Key, std::string>) {
    std::ostringstream s;
    s << p.unsafeGetTensorImpl();
    return s.str();
  } else {
    return static_cast<Key>(p.unsafeGetTensorImpl());
  }
}

using NamedParams = std::vector<std::pair<std::string, torch::Tensor>>;

void SaveOptimizerState(torch::optim::AdamW& opt, const NamedParams& params, WeightsFile& file) {
  auto& state = opt.state();
  for (const auto& [name, p] : params) {
    auto it = state.find(StateKey(state, p));
    if (it == state.end()) continue;
    auto& s = static_cast<torch::optim::AdamWParamState&>(*it->second);
    file.tensors.emplace_back("optim." + name + ".exp_avg", s.exp_avg());
    file.tensors.emplace_back("optim." + name + ".exp_avg_sq", s.exp_avg_sq());
    file.meta["optim." + name + ".step"] = std::to_string(s.step());
  }
}

void LoadOptimizerState(torch::optim::AdamW& opt, const NamedParams& params, const WeightsFile& file) {
  std::map<std::string, torch::Tensor> t(file.tensors.begin(), file.tensors.end());
  auto& state = opt.state();
  int restored = 0;
  for (const auto& [name, p] : params) {
    auto a = t.find("optim." + name + ".exp_avg"), b = t.find("optim." + name + ".exp_avg_sq");
    auto st = file.meta.find("optim." + name + ".step");
    if (a == t.end() || b == t.end() || st == file.meta.end()) continue;
    auto s = std::make_unique<torch::optim::AdamWParamState>();
    s->step(std::stoll(st->second));
    s->exp_avg(a->second.to(p.device()).to(p.dtype()).clone());
    s->exp_avg_sq(b->second.to(p.device()).to(p.dtype()).clone());
    state[StateKey(state, p)] = std::move(s);
    ++restored;
  }
  LOG_INFO << "restored optimizer state of " << restored << "/" << params.size() << " tensors";
}

struct LogRow {
  int step;
  double lr, loss, epe, val_epe;
};

// A PNG of the training loss (smoothed) and validation EPE, log scale.
void PlotCurves(const std::vector<LogRow>& rows, const std::string& path, const std::string& title,
                const std::string& val_label) {
  if (rows.size() < 2) return;
  PlotSeries loss{"train loss (EMA)"}, val{val_label};
  loss.colour = cv::Scalar(200, 60, 0);
  val.colour = cv::Scalar(0, 0, 220);
  val.markers = true;
  val.thickness = 1;
  double ema = rows[0].loss;
  for (const LogRow& r : rows) {
    ema = 0.95 * ema + 0.05 * r.loss;
    loss.x.push_back(r.step);
    loss.y.push_back(ema);
    if (r.val_epe > 0) {
      val.x.push_back(r.step);
      val.y.push_back(r.val_epe);
    }
  }
  PlotOptions o;
  o.title = title;
  o.x_label = "step";
  o.log_y = true;
  WriteLinePlot({loss, val}, o, path);
}

std::vector<LogRow> ReadLog(const std::string& path) {
  std::vector<LogRow> rows;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::stringstream s(line);
    std::string cell;
    std::vector<double> v;
    while (std::getline(s, cell, ',')) v.push_back(cell.empty() ? 0.0 : std::stod(cell));
    if (v.size() >= 5) rows.push_back({static_cast<int>(v[0]), v[1], v[2], v[3], v[4]});
  }
  return rows;
}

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

int RunTraining(const TrainOptions& o) {
  const std::string stage_name = ChoiceName(TrainingStageChoices(), o.stage);
  const bool matching = o.stage == TrainingStage::kMatching;
  SetThreads(o.threads);
  const torch::Device device = torch::cuda::is_available() ? torch::kCUDA : torch::kCPU;
  fs::create_directories(o.output_path);
  const std::string checkpoint_path = (fs::path(o.output_path) / "checkpoint.rgmw").string();
  const std::string log_path = (fs::path(o.output_path) / "log.csv").string();
  torch::manual_seed(o.seed);
  std::mt19937 rng(o.seed);

  // The network: from the checkpoint, from given weights, or new.
  MatcherNet net{nullptr};
  WeightsFile checkpoint;
  int step = 0;
  if (o.resume && fs::exists(checkpoint_path)) {
    checkpoint = ReadWeightsFile(checkpoint_path);
    if (checkpoint.meta["train.stage"] != stage_name) {
      RGM_USER_ERROR << checkpoint_path << ": checkpoint is of stage '" << checkpoint.meta["train.stage"]
                     << "', not '" << stage_name << "'";
    }
    net = MatcherNetFromFile(checkpoint, checkpoint_path, "optim.");
    step = std::stoi(checkpoint.meta["train.step"]);
    std::istringstream(checkpoint.meta["train.rng"]) >> rng;
    torch::manual_seed(o.seed + step);
    LOG_INFO << "resuming " << stage_name << " training at step " << step << " from " << checkpoint_path;
  } else if (!o.init_weights.empty()) {
    net = LoadMatcherNet(o.init_weights);
    LOG_INFO << "starting from " << o.init_weights;
  } else {
    if (!matching) RGM_USER_ERROR << "the uncertainty stage needs --init_weights (a trained matcher)";
    net = MatcherNet(PresetOptions(o.preset));
  }
  net->to(device);
  const RGMOptions& net_options = net->options();
  const bool bfloat16 = UseBfloat16(o.precision, device.is_cuda());
  net->matcher->set_bfloat16(bfloat16);

  // Parameters trained in this stage; the others are frozen.
  NamedParams trained;
  for (auto& p : net->named_parameters(true)) {
    const bool is_matcher = p.key().rfind("matcher.", 0) == 0;
    const bool train_it = matching ? is_matcher : !is_matcher;
    p.value().set_requires_grad(train_it);
    if (train_it) trained.emplace_back(p.key(), p.value());
  }
  std::vector<torch::Tensor> params;
  int64_t count = 0;
  for (auto& [n, p] : trained) {
    params.push_back(p);
    count += p.numel();
  }
  torch::optim::AdamW optimizer(params, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));
  if (!checkpoint.tensors.empty()) LoadOptimizerState(optimizer, trained, checkpoint);

  // Data: photos split into training and held-out validation photos.
  TrainingData data = MakeTrainingData(o);
  LOG_INFO << "stage " << stage_name << ", preset " << net_options.preset << ", " << count
           << " trained parameters, device " << (device.is_cuda() ? "CUDA" : "CPU") << ", "
           << torch::get_num_threads() << " threads, " << (bfloat16 ? "bfloat16" : "float32")
           << (o.prefetch ? ", batches made ahead on their own thread" : "");
  LOG_INFO << "data: " << data.train->Name() << "; " << data.validation.size() << " validation batches";

  std::ofstream log(log_path, std::ios::app);
  if (fs::file_size(log_path) == 0) {
    log << (matching ? "step,lr,loss,epe,val_epe,val_pck1,val_pck3,val_pck5,sec_per_step\n"
                                  : "step,lr,loss,epe,val_bce,val_certain_fraction,val_certain_epe,val_certain_pck3,"
                                    "sec_per_step\n");
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);

  // Batches: made from `rng` in order, the next one on its own thread while
  // a step runs (--prefetch). A checkpoint stores the random state from which
  // the next step's batch is made, so a resumed run sees the same batches.
  std::mt19937 next_batch_rng = rng;
  const auto make_batch = [&data, &o](std::mt19937* r) {
    std::vector<FlowSample> samples;
    for (int i = 0; i < o.batch_size; ++i) samples.push_back(data.train->Sample(*r));
    return ToBatch(samples);
  };
  std::future<FlowBatch> pending;
  const auto start_batch = [&]() {
    next_batch_rng = rng;
    if (o.prefetch) pending = std::async(std::launch::async, make_batch, &rng);
  };
  const auto take_batch = [&]() {
    if (!o.prefetch) return make_batch(&rng);
    return pending.get();
  };
  double data_wait_seconds = 0;

  // Validation on the held-out batches. The uncertainty stage also scores
  // the head: binary cross-entropy against its training target, and how
  // accurate the flow is where it says "certain" (> 0.5).
  struct Validation {
    FlowMetrics flow;
    double bce = 0, certain_fraction = 0, certain_epe = 0, certain_pck3 = 0;
    double threshold = 0.5, threshold_f1 = 0;  // certainty with the best F1 against the target
  };
  auto validate = [&]() {
    torch::NoGradGuard no_grad;
    net->eval();
    Validation v;
    FlowMetrics& total = v.flow;
    double certain = 0, certain_err = 0, certain_ok = 0, pixels = 0;
    std::vector<torch::Tensor> certainties, targets;
    for (const FlowBatch& b : data.validation) {
      auto out = net->matcher->forward(b.image0.to(device), b.image1.to(device), net_options.eval_iters, false);
      // On the visible pixels (P): the figure stays comparable across sources
      // whose loss masks differ.
      FlowMetrics m = ComputeFlowMetrics(out.flow.cpu(), b.flow, b.visible);
      total.epe += m.epe * m.count;
      total.pck1 += m.pck1 * m.count;
      total.pck3 += m.pck3 * m.count;
      total.pck5 += m.pck5 * m.count;
      total.count += m.count;
      if (!matching) {
        auto logits = net->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref, out.feat_half_tgt, out.flow)
                          .squeeze(1).cpu();
        const auto err = (out.flow.cpu() - b.flow).pow(2).sum(1).sqrt();
        const auto target = CertaintyTarget(b.visible, err, o.certainty_max_epe);
        v.bce += torch::binary_cross_entropy_with_logits(logits, target).item<double>() / data.validation.size();
        const auto seen = b.visible > 0.5;
        certainties.push_back(torch::sigmoid(logits).masked_select(seen));
        targets.push_back(target.masked_select(seen));
        const auto sure = (logits > 0).logical_and(b.visible > 0.5);
        pixels += (b.visible > 0.5).sum().item<double>();
        certain += sure.sum().item<double>();
        certain_err += err.masked_select(sure).sum().item<double>();
        certain_ok += err.lt(3.0).logical_and(sure).sum().item<double>();
      }
    }
    net->train();
    if (total.count > 0) {
      total.epe /= total.count;
      total.pck1 /= total.count;
      total.pck3 /= total.count;
      total.pck5 /= total.count;
    }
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
  };

  auto save = [&](const std::string& reason) {
    WeightsFile file;
    WriteOptionsMeta(net_options, &file.meta);
    file.meta["train.stage"] = stage_name;
    file.meta["train.step"] = std::to_string(step);
    file.meta["train.max_steps"] = std::to_string(o.max_steps);
    file.meta["train.data"] = data.train->Name();
    std::ostringstream r;
    r << next_batch_rng;
    file.meta["train.rng"] = r.str();
    file.tensors = StateOf(*net);
    SaveOptimizerState(optimizer, trained, file);
    WriteWeightsFile(checkpoint_path, file);
    std::map<std::string, std::string> facts = {
        {"train.stage", stage_name}, {"train.step", std::to_string(step)}, {"train.data", data.train->Name()}};
    if (!matching) {
      // The head's threshold travels with it (--Anchors/--Sampling.min_certainty default to it).
      const Validation v = validate();
      facts["certainty.threshold"] = std::to_string(v.threshold);
      facts["certainty.max_epe"] = std::to_string(o.certainty_max_epe);
      LOG_INFO << "certainty calibrated on the held-out pairs: certain from " << v.threshold << " (F1 "
               << v.threshold_f1 << " against 'visible" << (o.certainty_max_epe > 0 ? " and flow error under " +
                  std::to_string(o.certainty_max_epe) + " px" : std::string()) << "')";
    }
    SaveMatcherNet(net, (fs::path(o.output_path) / "model.rgmw").string(), false, facts);
    log.flush();
    PlotCurves(ReadLog(log_path), (fs::path(o.output_path) / "loss.png").string(),
               "RGM " + net_options.preset + " " + stage_name + " training",
               matching ? "validation EPE (px)" : "validation BCE");
    LOG_INFO << "checkpoint at step " << step << " (" << reason << ") -> " << checkpoint_path;
  };

  const int end_step = o.stop_after > 0 ? std::min(o.max_steps, step + o.stop_after) : o.max_steps;
  ProgressBar bar(stage_name + " training", o.max_steps, "steps", step);
  net->train();
  Timer window;
  int window_steps = 0;
  start_batch();
  while (step < end_step && !g_stop_requested) {
    Timer wait;
    FlowBatch batch = take_batch();
    data_wait_seconds += wait.ElapsedSeconds();
    if (step + 1 < end_step) start_batch();
    else next_batch_rng = rng;  // no batch in flight: the state is the next batch's
    auto i0 = batch.image0.to(device), i1 = batch.image1.to(device);
    auto gt = batch.flow.to(device), valid = batch.valid.to(device), visible = batch.visible.to(device);
    const double lr = ScheduledLearningRate(o, step);
    for (auto& group : optimizer.param_groups()) static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);

    torch::Tensor loss, final_flow;
    if (matching) {
      auto out = net->matcher->forward(i0, i1, net_options.train_iters, true);
      loss = SequenceLoss(out.flow_preds, gt, valid, o.gamma);
      final_flow = out.flow;
    } else {
      RGMOutput out;
      {
        torch::NoGradGuard no_grad;
        // The iterations matching will use: the head learns the errors of those flows.
        out = net->matcher->forward(i0, i1, net_options.eval_iters, false);
      }
      auto logits = net->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref, out.feat_half_tgt,
                                              out.flow).squeeze(1);
      // Certain = seen in the target (P) and accurate.
      const auto target = CertaintyTarget(visible, (out.flow - gt).pow(2).sum(1).sqrt(), o.certainty_max_epe);
      loss = torch::binary_cross_entropy_with_logits(logits, target);
      final_flow = out.flow;
    }
    optimizer.zero_grad();
    loss.backward();
    torch::nn::utils::clip_grad_norm_(params, o.clip_grad);
    optimizer.step();
    ++step;
    ++window_steps;

    const double loss_value = loss.item<double>();
    if (!std::isfinite(loss_value)) {
      RGM_USER_ERROR << "training diverged at step " << step << " (loss " << loss_value
                     << "); resume from the last checkpoint with a lower --lr";
    }
    const FlowMetrics m = ComputeFlowMetrics(final_flow.detach().cpu(), batch.flow, batch.visible);
    Validation val;
    const FlowMetrics& v = val.flow;
    const bool do_val = o.validate_every > 0 && (step % o.validate_every == 0 || step == end_step);
    if (do_val) val = validate();
    const double sec = window.ElapsedSeconds() / window_steps;
    log << step << "," << lr << "," << loss_value << "," << m.epe << ",";
    if (!do_val) log << ",,,";
    else if (matching) log << v.epe << "," << v.pck1 << "," << v.pck3 << "," << v.pck5;
    else log << val.bce << "," << val.certain_fraction << "," << val.certain_epe << "," << val.certain_pck3;
    log << "," << sec << "\n";
    if (step % 20 == 0) {
      window.Restart();
      window_steps = 0;
    }
    char status[160];
    std::snprintf(status, sizeof(status), "loss %.3f epe %.2f lr %.1e", loss_value, m.epe, lr);
    bar.Advance(1, status);
    if (do_val && matching) {
      LOG_INFO << "step " << step << ": validation EPE " << v.epe << " px, PCK-1/3/5 " << 100 * v.pck1 << "/"
               << 100 * v.pck3 << "/" << 100 * v.pck5 << " %";
    } else if (do_val) {
      LOG_INFO << "step " << step << ": validation BCE " << val.bce << ", certain (> 0.5) " << 100 * val.certain_fraction
               << " % of valid pixels, their EPE " << val.certain_epe << " px and PCK-3 " << 100 * val.certain_pck3
               << " % (all valid pixels: EPE " << v.epe << " px, PCK-3 " << 100 * v.pck3 << " %)";
    }
    if (step % o.checkpoint_every == 0) save("interval");
  }
  bar.Finish();
  if (pending.valid()) pending.wait();
  LOG_INFO << "waited " << data_wait_seconds << " s for training batches in this run";
  save(g_stop_requested ? "signal" : "end");
  return 0;
}

}  // namespace rgm
