// The network with its uncertainty head, and its weights on disk.
//
// File format (little-endian): "RGMW", u32 version, u32 n_meta, n_meta x
// (string key, string value), u32 n_tensors, n_tensors x (string name, u8
// dtype [0 = f32, 1 = f16, 2 = i64], u32 ndim, ndim x i64 size, raw data),
// "END!", then (version 2) u64 checksum: FNV-1a of every byte before it.
// Strings are u32 length + bytes. The metadata holds the RGMOptions (so
// loading rebuilds the right network) and free-form training facts. Reading
// verifies the checksum; version 1 files (no checksum) load with a warning.
// Writes go to a temporary file renamed into place.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "network/options.h"
#include "network/rgm.h"
#include "network/uncertainty.h"

namespace rgm {

// The matcher and its uncertainty head; parameters are "matcher.*" and
// "uncertainty.*", so the head can be trained with the matcher frozen.
class MatcherNetImpl : public torch::nn::Module {
 public:
  explicit MatcherNetImpl(const RGMOptions& options);
  RGM matcher{nullptr};
  UncertaintyHead uncertainty{nullptr};
  const RGMOptions& options() const { return matcher->options(); }
};
TORCH_MODULE(MatcherNet);

using NamedTensors = std::vector<std::pair<std::string, torch::Tensor>>;

struct WeightsFile {
  std::map<std::string, std::string> meta;
  NamedTensors tensors;
  uint64_t checksum = 0;  // as read (0: a version 1 file, which has none)
  uint64_t content_hash = 0;  // FNV-1a of every byte before the checksum, computed on reading (any version)
};

// The checksum as users see it: 16 hex digits.
std::string ChecksumHex(uint64_t checksum);

// Writes tensors (moved to CPU; floating ones as f16 when `half`).
void WriteWeightsFile(const std::string& path, const WeightsFile& file, bool half = false);
// Reads a file; throws UserError naming the file when it is not a valid one.
WeightsFile ReadWeightsFile(const std::string& path);

// Parameters and buffers of a module, by name.
NamedTensors StateOf(const torch::nn::Module& module);
// Copies `tensors` into the module's parameters and buffers, strictly: a
// UserError lists every missing, unexpected and mis-shaped tensor.
void LoadStateStrict(torch::nn::Module& module, const NamedTensors& tensors, const std::string& source);

// Records `options` in a file's metadata ("option.KEY"), as loading reads them.
void WriteOptionsMeta(const RGMOptions& options, std::map<std::string, std::string>* meta);

// Saves a network with its options and `extra` metadata.
void SaveMatcherNet(MatcherNet& net, const std::string& path, bool half = false,
                    const std::map<std::string, std::string>& extra = {});
// Rebuilds the network from the options in the file and loads its weights
// (a training checkpoint's optimizer state, "optim.*", is ignored).
// `meta`, when given, receives the file's metadata and "file.content_hash",
// the hash of its bytes as 16 hex digits (what identifies the model, for
// any version).
MatcherNet LoadMatcherNet(const std::string& path, std::map<std::string, std::string>* meta = nullptr);
// The same from a file already read, ignoring tensors whose names start with
// `ignore_prefix` (a training checkpoint's "optim." state).
MatcherNet MatcherNetFromFile(const WeightsFile& file, const std::string& path, const std::string& ignore_prefix = "");

// The shipped model: next to the binary (../models, ../../models,
// ../share/rgm) or in the source tree. Empty when not found.
std::string DefaultWeightsPath();

}  // namespace rgm
