// Options of the RGM matching network (Zhang et al., "RGM: A Robust
// Generalizable Matching Model"), with the presets we ship.
//
// Scales are indexed s = 0, 1, 2 for 1/8, 1/4 and 1/2 of the input.
#pragma once

#include <array>
#include <map>
#include <string>

namespace rgm {

struct RGMOptions {
  // Name of the preset these options started from ("small", "paper", ...).
  std::string preset = "small";

  // Width of the backbone CNN at 1/2, 1/4, 1/8.
  std::array<int, 3> cnn_dims = {24, 48, 64};
  // Feature width used for matching at 1/8, 1/4, 1/2 (after projection).
  std::array<int, 3> feature_dims = {64, 48, 32};

  // Transformer blocks (self + cross attention) at 1/8 and 1/4.
  std::array<int, 2> attn_layers = {2, 1};
  // Windows per side for Swin-style split attention at 1/8 and 1/4.
  std::array<int, 2> attn_splits = {2, 8};
  // Expansion of the feed-forward network of each transformer layer.
  int ffn_expansion = 2;

  // Levels of the average-pooled all-pairs correlation pyramid at 1/8.
  int corr_levels = 4;
  // Lookup radius per scale: square window at 1/8, L1 ball at 1/4 and 1/2.
  std::array<int, 3> radii = {4, 4, 2};

  // GRU hidden width, context width and motion-feature width per scale.
  std::array<int, 3> hidden_dims = {48, 32, 16};
  std::array<int, 3> context_dims = {32, 24, 16};
  std::array<int, 3> motion_dims = {48, 32, 16};
  // Kernel of the GRU's update and reset gates (3 as RAFT; 1 costs 2.5x less,
  // the candidate state keeps its 3x3 kernel).
  int gru_gate_kernel = 1;
  // Width of the flow and mask heads as a multiple of the hidden width.
  int head_factor = 1;

  // Refinement iterations per scale during training and evaluation.
  std::array<int, 3> train_iters = {7, 4, 2};
  std::array<int, 3> eval_iters = {12, 12, 2};

  // Initialise the 1/8 flow by global matching (softmax over the all-pairs
  // correlation, as GMFlow) instead of zero flow. Not in the RGM paper; it
  // shortens training a lot, which matters on a CPU budget.
  bool global_init = true;

  // Width of the hidden layers of the uncertainty head.
  int uncertainty_dims = 16;

  // Input sides must be multiples of this (attention windows with shifts).
  int SizeMultiple() const;
  // A UserError "network option NAME VALUE: REQUIREMENT" for a bad field
  // (the options come from a preset or a weights file, whose reader adds
  // the file's name; none is a flag).
  void Check() const;

  // Serialises to "key=value" pairs, and back (unknown keys are an error).
  std::map<std::string, std::string> ToMap() const;
  static RGMOptions FromMap(const std::map<std::string, std::string>& map);
};

// "small": sized to train on 2 CPU cores. "medium": small with wider 1/8
// features and GRU and a third 1/8 transformer block (the capacity probe).
// "paper": the widths of GMFlow and RAFT (128-d features, 6 transformer
// blocks at 1/8, 128-d GRUs).
RGMOptions PresetOptions(const std::string& name);

// Parses a command-line list of refinement iterations per scale ("4,2,1":
// 1/8, 1/4, 1/2). Raises a user error naming `option_name` unless it holds
// exactly three counts >= 0.
std::array<int, 3> ParseIterations(const std::string& text, const std::string& option_name);

}  // namespace rgm
