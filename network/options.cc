#include "network/options.h"

#include "util/logging.h"
#include "util/options.h"

#include <sstream>
#include <stdexcept>
#include <vector>

namespace rgm {
namespace {

template <size_t N>
std::string JoinArray(const std::array<int, N>& a) {
  std::ostringstream out;
  for (size_t i = 0; i < N; ++i) out << (i ? "," : "") << a[i];
  return out.str();
}

template <size_t N>
std::array<int, N> SplitArray(const std::string& key, const std::string& text) {
  std::array<int, N> a{};
  std::stringstream stream(text);
  std::string item;
  size_t i = 0;
  while (std::getline(stream, item, ',')) {
    if (i >= N) RGM_USER_ERROR << "network option " << key << " '" << text << "': too many values";
    try {
      a[i++] = std::stoi(item);
    } catch (const std::exception&) {
      RGM_USER_ERROR << "network option " << key << " '" << text << "': '" << item << "' is not an integer";
    }
  }
  if (i != N) RGM_USER_ERROR << "network option " << key << " '" << text << "': expected " << N << " values";
  return a;
}

// A network option's check: a UserError "network option NAME VALUE: REQUIREMENT".
void CheckNetworkOption(bool ok, const char* name, int value, const char* requirement) {
  if (!ok) RGM_USER_ERROR << "network option " << name << " " << value << ": " << requirement;
}

void CheckPositive(const char* name, int value) { CheckNetworkOption(value > 0, name, value, "must be positive"); }

}  // namespace

int RGMOptions::SizeMultiple() const {
  // 1/8 features split in attn_splits[0] windows with a half-window shift, and
  // 1/4 features in attn_splits[1] windows.
  const int m8 = 8 * attn_splits[0] * 2;
  const int m4 = 4 * attn_splits[1] * 2;
  int m = m8 > m4 ? m8 : m4;
  if (m % m8 != 0 || m % m4 != 0) m = m8 * m4;
  return m;
}

void RGMOptions::Check() const {
  for (int s = 0; s < 3; ++s) {
    CheckPositive("cnn_dims", cnn_dims[s]);
    CheckPositive("feature_dims", feature_dims[s]);
    CheckPositive("hidden_dims", hidden_dims[s]);
    CheckPositive("context_dims", context_dims[s]);
    CheckNetworkOption(motion_dims[s] >= 8, "motion_dims", motion_dims[s], "must be at least 8");
    CheckPositive("radii", radii[s]);
    CheckNetworkOption(train_iters[s] >= 0, "train_iters", train_iters[s], "must not be negative");
    CheckNetworkOption(eval_iters[s] >= 0, "eval_iters", eval_iters[s], "must not be negative");
  }
  for (int s = 0; s < 2; ++s) {
    CheckNetworkOption(attn_layers[s] >= 0, "attn_layers", attn_layers[s], "must not be negative");
    CheckPositive("attn_splits", attn_splits[s]);
  }
  CheckPositive("ffn_expansion", ffn_expansion);
  CheckPositive("corr_levels", corr_levels);
  CheckPositive("uncertainty_dims", uncertainty_dims);
  CheckPositive("head_factor", head_factor);
  CheckNetworkOption(gru_gate_kernel == 1 || gru_gate_kernel == 3, "gru_gate_kernel", gru_gate_kernel, "must be 1 or 3");
  for (int s = 0; s < 2; ++s) {
    CheckNetworkOption(feature_dims[s] % 4 == 0, "feature_dims", feature_dims[s],
                       "must be divisible by 4 at 1/8 and 1/4");
  }
}

std::map<std::string, std::string> RGMOptions::ToMap() const {
  return {{"preset", preset},
          {"cnn_dims", JoinArray(cnn_dims)},
          {"feature_dims", JoinArray(feature_dims)},
          {"attn_layers", JoinArray(attn_layers)},
          {"attn_splits", JoinArray(attn_splits)},
          {"ffn_expansion", std::to_string(ffn_expansion)},
          {"corr_levels", std::to_string(corr_levels)},
          {"radii", JoinArray(radii)},
          {"hidden_dims", JoinArray(hidden_dims)},
          {"context_dims", JoinArray(context_dims)},
          {"motion_dims", JoinArray(motion_dims)},
          {"train_iters", JoinArray(train_iters)},
          {"eval_iters", JoinArray(eval_iters)},
          {"global_init", global_init ? "1" : "0"},
          {"uncertainty_dims", std::to_string(uncertainty_dims)},
          {"gru_gate_kernel", std::to_string(gru_gate_kernel)},
          {"head_factor", std::to_string(head_factor)}};
}

RGMOptions RGMOptions::FromMap(const std::map<std::string, std::string>& map) {
  RGMOptions o;
  for (const auto& [key, value] : map) {
    if (key == "preset") o.preset = value;
    else if (key == "cnn_dims") o.cnn_dims = SplitArray<3>(key, value);
    else if (key == "feature_dims") o.feature_dims = SplitArray<3>(key, value);
    else if (key == "attn_layers") o.attn_layers = SplitArray<2>(key, value);
    else if (key == "attn_splits") o.attn_splits = SplitArray<2>(key, value);
    else if (key == "ffn_expansion") o.ffn_expansion = std::stoi(value);
    else if (key == "corr_levels") o.corr_levels = std::stoi(value);
    else if (key == "radii") o.radii = SplitArray<3>(key, value);
    else if (key == "hidden_dims") o.hidden_dims = SplitArray<3>(key, value);
    else if (key == "context_dims") o.context_dims = SplitArray<3>(key, value);
    else if (key == "motion_dims") o.motion_dims = SplitArray<3>(key, value);
    else if (key == "train_iters") o.train_iters = SplitArray<3>(key, value);
    else if (key == "eval_iters") o.eval_iters = SplitArray<3>(key, value);
    else if (key == "global_init") o.global_init = value == "1";
    else if (key == "uncertainty_dims") o.uncertainty_dims = std::stoi(value);
    else if (key == "gru_gate_kernel") o.gru_gate_kernel = std::stoi(value);
    else if (key == "head_factor") o.head_factor = std::stoi(value);
    else RGM_USER_ERROR << "unknown network option '" << key << "'";
  }
  o.Check();
  return o;
}

RGMOptions PresetOptions(const std::string& name) {
  // Each preset: the options it changes from the defaults (RGMOptions), in
  // the key=value form of a weights file's option metadata.
  static const std::map<std::string, std::string> presets = {
      // Fewer evaluation iterations than the paper's {12, 12, 2}: as accurate on
      // this model (MODEL.md), 0.9 s instead of 1.9 s a 512x384 pair (BENCHMARKS.md).
      {"small", "eval_iters=4,2,1"},
      // The capacity probe of MODEL.md: wider 1/8 features, a third transformer
      // block at 1/8 and a wider 1/8 GRU (about 2x the parameters).
      {"medium", "preset=medium cnn_dims=24,48,96 feature_dims=96,48,32 attn_layers=3,1 hidden_dims=64,32,16 "
                 "context_dims=48,24,16 motion_dims=64,32,16 eval_iters=4,2,1"},
      {"paper", "preset=paper cnn_dims=64,96,128 feature_dims=128,128,128 attn_layers=6,3 attn_splits=2,4 "
                "ffn_expansion=4 hidden_dims=128,128,128 context_dims=128,128,128 motion_dims=128,128,128 "
                "global_init=0 uncertainty_dims=32 gru_gate_kernel=3 head_factor=2"},
      // For tests: the same structure at a width that runs in milliseconds.
      {"tiny", "preset=tiny cnn_dims=8,16,24 feature_dims=24,16,8 attn_layers=1,1 attn_splits=2,4 hidden_dims=16,12,8 "
               "context_dims=8,8,8 motion_dims=16,12,8 train_iters=2,2,1 eval_iters=2,2,1 uncertainty_dims=8"},
  };
  const auto it = presets.find(name);
  if (it == presets.end()) {
    throw std::invalid_argument("unknown RGM preset '" + name + "' (small, medium, paper, tiny)");
  }
  std::map<std::string, std::string> changed;
  std::istringstream words(it->second);
  for (std::string word; words >> word;) changed[word.substr(0, word.find('='))] = word.substr(word.find('=') + 1);
  return RGMOptions::FromMap(changed);
}

std::array<int, 3> ParseIterations(const std::string& text, const std::string& option_name) {
  const std::vector<int> v = ParseIntList(text, option_name);
  if (v.size() != 3) {
    RGM_USER_ERROR << "--" << option_name << " takes three counts (1/8, 1/4, 1/2), e.g. 4,2,1; got '" << text << "'";
  }
  for (int n : v) {
    if (n < 0) RGM_USER_ERROR << "--" << option_name << ": iteration counts must be >= 0, got '" << text << "'";
  }
  return {v[0], v[1], v[2]};
}

}  // namespace rgm
