#include "network/weights.h"

#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <vector>

#include "util/hash.h"
#include "util/logging.h"

namespace rgm {
namespace {

constexpr uint32_t kVersion = 2;  // 1: no checksum
const std::string kOptionPrefix = "option.";

class Writer {
 public:
  explicit Writer(std::ofstream& out) : out_(out) {}
  void U32(uint32_t v) { Bytes(&v, 4); }
  void I64(int64_t v) { Bytes(&v, 8); }
  void Str(const std::string& s) {
    U32(static_cast<uint32_t>(s.size()));
    Bytes(s.data(), s.size());
  }
  void Bytes(const void* data, size_t n) {
    out_.write(static_cast<const char*>(data), n);
    hash_ = Fnv1a(hash_, data, n);
  }
  uint64_t hash() const { return hash_; }

 private:
  std::ofstream& out_;
  uint64_t hash_ = kFnvOffset;
};

class Reader {
 public:
  Reader(std::ifstream& in, const std::string& path) : in_(in), path_(path) {}
  void Bytes(void* data, size_t n) {
    in_.read(static_cast<char*>(data), n);
    if (!in_ || static_cast<size_t>(in_.gcount()) != n) RGM_USER_ERROR << path_ << ": weights file is truncated";
    hash_ = Fnv1a(hash_, data, n);
  }
  uint64_t hash() const { return hash_; }
  uint32_t U32() {
    uint32_t v;
    Bytes(&v, 4);
    return v;
  }
  int64_t I64() {
    int64_t v;
    Bytes(&v, 8);
    return v;
  }
  std::string Str() {
    const uint32_t n = U32();
    if (n > (1u << 20)) RGM_USER_ERROR << path_ << ": weights file is corrupt (string of " << n << " bytes)";
    std::string s(n, '\0');
    Bytes(s.data(), n);
    return s;
  }

 private:
  std::ifstream& in_;
  const std::string& path_;
  uint64_t hash_ = kFnvOffset;
};

}  // namespace

void WriteWeightsFile(const std::string& path, const WeightsFile& file, bool half) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) RGM_USER_ERROR << path << ": cannot write weights file";
    Writer w(out);
    w.Bytes("RGMW", 4);
    w.U32(kVersion);
    w.U32(static_cast<uint32_t>(file.meta.size()));
    for (const auto& [k, v] : file.meta) {
      w.Str(k);
      w.Str(v);
    }
    w.U32(static_cast<uint32_t>(file.tensors.size()));
    for (const auto& [name, tensor] : file.tensors) {
      torch::Tensor t = tensor.detach().to(torch::kCPU).contiguous();
      uint8_t dtype;
      if (t.scalar_type() == torch::kInt64) {
        dtype = 2;
      } else if (half || t.scalar_type() == torch::kFloat16) {
        t = t.to(torch::kFloat16);
        dtype = 1;
      } else {
        t = t.to(torch::kFloat32);
        dtype = 0;
      }
      w.Str(name);
      w.Bytes(&dtype, 1);
      w.U32(static_cast<uint32_t>(t.dim()));
      for (int64_t s : t.sizes()) w.I64(s);
      w.Bytes(t.data_ptr(), t.numel() * t.element_size());
    }
    w.Bytes("END!", 4);
    const uint64_t checksum = w.hash();
    out.write(reinterpret_cast<const char*>(&checksum), 8);
    if (!out) RGM_USER_ERROR << path << ": error while writing weights file (disk full?)";
  }
  std::filesystem::rename(tmp, path);
}

std::string ChecksumHex(uint64_t checksum) { return Hex16(checksum); }

WeightsFile ReadWeightsFile(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) RGM_USER_ERROR << path << ": is a folder, not a weights file";
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": weights file does not exist or cannot be read";
  Reader r(in, path);
  char magic[4];
  r.Bytes(magic, 4);
  if (std::memcmp(magic, "RGMW", 4) != 0) RGM_USER_ERROR << path << ": not an RGM weights file";
  const uint32_t version = r.U32();
  if (version != 1 && version != kVersion) {
    RGM_USER_ERROR << path << ": weights file version " << version << " is not supported (this rgm reads 1 and " << kVersion
                   << ")";
  }
  WeightsFile file;
  const uint32_t n_meta = r.U32();
  for (uint32_t i = 0; i < n_meta; ++i) {
    std::string k = r.Str();
    file.meta[k] = r.Str();
  }
  const uint32_t n = r.U32();
  for (uint32_t i = 0; i < n; ++i) {
    std::string name = r.Str();
    uint8_t dtype;
    r.Bytes(&dtype, 1);
    const uint32_t ndim = r.U32();
    if (ndim > 8 || dtype > 2) RGM_USER_ERROR << path << ": weights file is corrupt at tensor " << name;
    std::vector<int64_t> sizes(ndim);
    for (auto& s : sizes) s = r.I64();
    const auto type = dtype == 0 ? torch::kFloat32 : dtype == 1 ? torch::kFloat16 : torch::kInt64;
    torch::Tensor t = torch::empty(sizes, torch::TensorOptions().dtype(type));
    r.Bytes(t.data_ptr(), t.numel() * t.element_size());
    file.tensors.emplace_back(std::move(name), t);
  }
  char end[4];
  r.Bytes(end, 4);
  if (std::memcmp(end, "END!", 4) != 0) RGM_USER_ERROR << path << ": weights file is corrupt (bad end marker)";
  file.content_hash = r.hash();
  if (version == 1) {
    LOG_WARN << path << ": weights file without a checksum (version 1); rewrite it with rgm export to add one";
    return file;
  }
  const uint64_t computed = r.hash();
  uint64_t stored = 0;
  in.read(reinterpret_cast<char*>(&stored), 8);
  if (!in || in.gcount() != 8) RGM_USER_ERROR << path << ": weights file is truncated (no checksum)";
  if (stored != computed) {
    RGM_USER_ERROR << path << ": weights file is corrupt: checksum " << ChecksumHex(computed) << " does not match the "
                   << ChecksumHex(stored) << " it was written with (a damaged copy? copy or export it again)";
  }
  file.checksum = stored;
  return file;
}

NamedTensors StateOf(const torch::nn::Module& module) {
  NamedTensors state;
  for (const auto& p : module.named_parameters(true)) state.emplace_back(p.key(), p.value());
  for (const auto& b : module.named_buffers(true)) state.emplace_back(b.key(), b.value());
  return state;
}

void LoadStateStrict(torch::nn::Module& module, const NamedTensors& tensors, const std::string& source) {
  std::map<std::string, torch::Tensor> given(tensors.begin(), tensors.end());
  std::vector<std::string> missing, mismatched;
  std::set<std::string> used;
  NamedTensors own = StateOf(module);
  for (const auto& [name, target] : own) {
    auto it = given.find(name);
    if (it == given.end()) {
      missing.push_back(name);
      continue;
    }
    used.insert(name);
    if (it->second.sizes() != target.sizes()) {
      std::ostringstream m;
      m << name << " (file " << it->second.sizes() << ", network " << target.sizes() << ")";
      mismatched.push_back(m.str());
    }
  }
  std::vector<std::string> unexpected;
  for (const auto& [name, t] : given) {
    if (!used.count(name)) unexpected.push_back(name);
  }
  if (!missing.empty() || !mismatched.empty() || !unexpected.empty()) {
    std::ostringstream m;
    m << source << ": weights do not fit the network:";
    auto list = [&](const char* what, const std::vector<std::string>& names) {
      if (names.empty()) return;
      m << " " << names.size() << " " << what << " [";
      for (size_t i = 0; i < names.size() && i < 8; ++i) m << (i ? ", " : "") << names[i];
      if (names.size() > 8) m << ", ...";
      m << "];";
    };
    list("missing", missing);
    list("unexpected", unexpected);
    list("mis-shaped", mismatched);
    RGM_USER_ERROR << m.str();
  }
  torch::NoGradGuard no_grad;
  for (auto& [name, target] : own) target.copy_(given[name].to(target.dtype()));
}

MatcherNetImpl::MatcherNetImpl(const RGMOptions& options) {
  matcher = register_module("matcher", RGM(options));
  uncertainty = register_module("uncertainty", UncertaintyHead(options.feature_dims[2], options.uncertainty_dims));
}

void WriteOptionsMeta(const RGMOptions& options, std::map<std::string, std::string>* meta) {
  for (const auto& [k, v] : options.ToMap()) (*meta)[kOptionPrefix + k] = v;
}

void SaveMatcherNet(MatcherNet& net, const std::string& path, bool half,
                    const std::map<std::string, std::string>& extra) {
  WeightsFile file;
  WriteOptionsMeta(net->options(), &file.meta);
  for (const auto& [k, v] : extra) file.meta[k] = v;
  file.tensors = StateOf(*net);
  WriteWeightsFile(path, file, half);
}

MatcherNet MatcherNetFromFile(const WeightsFile& file, const std::string& path, const std::string& ignore_prefix) {
  std::map<std::string, std::string> option_map;
  for (const auto& [k, v] : file.meta) {
    if (k.rfind(kOptionPrefix, 0) == 0) option_map[k.substr(kOptionPrefix.size())] = v;
  }
  if (option_map.empty()) RGM_USER_ERROR << path << ": weights file records no network options";
  RGMOptions options;
  try {
    options = RGMOptions::FromMap(option_map);
  } catch (const std::exception& e) {
    RGM_USER_ERROR << path << ": " << e.what();
  }
  MatcherNet net(options);
  NamedTensors tensors;
  for (const auto& [name, t] : file.tensors) {
    if (ignore_prefix.empty() || name.rfind(ignore_prefix, 0) != 0) tensors.emplace_back(name, t);
  }
  LoadStateStrict(*net, tensors, path);
  return net;
}

MatcherNet LoadMatcherNet(const std::string& path, std::map<std::string, std::string>* meta) {
  WeightsFile file = ReadWeightsFile(path);
  // A training checkpoint matches too: its optimizer state is left aside.
  MatcherNet net = MatcherNetFromFile(file, path, "optim.");
  if (meta) {
    *meta = file.meta;
    (*meta)["file.content_hash"] = ChecksumHex(file.content_hash);
  }
  return net;
}

std::string DefaultWeightsPath() {
  namespace fs = std::filesystem;
  const std::string file = "models/rgm_small.rgmw";
  std::vector<fs::path> roots;
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n > 0) {
    buf[n] = '\0';
    const fs::path exe_dir = fs::path(buf).parent_path();
    roots = {exe_dir, exe_dir.parent_path(), exe_dir.parent_path().parent_path(), exe_dir.parent_path() / "share/rgm"};
  }
#ifdef RGM_SOURCE_DIR
  roots.emplace_back(RGM_SOURCE_DIR);
#endif
  for (const auto& r : roots) {
    std::error_code ec;
    if (fs::exists(r / file, ec)) return (r / file).string();
  }
  return "";
}

}  // namespace rgm
