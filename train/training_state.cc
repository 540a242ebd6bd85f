#include "train/training_state.h"

#include <fstream>
#include <sstream>
#include <type_traits>

#include "util/logging.h"
#include "util/plot.h"

namespace rgm {
namespace {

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

}  // namespace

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

}  // namespace rgm
