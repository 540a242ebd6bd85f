#include "matcher/precision.h"

#include <ATen/autocast_mode.h>
#include <torch/version.h>

#include <cstdlib>
#include <fstream>
#include <sstream>

namespace rgm {

const ChoiceTable<Precision>& PrecisionChoices() {
  static const ChoiceTable<Precision> table = {
      {"float32", Precision::kFloat32},
      {"bfloat16", Precision::kBfloat16},
      {"mixed", Precision::kMixed},
      {"auto", Precision::kAuto}};
  return table;
}

Precision ResolvePrecision(Precision precision, bool on_gpu) {
  if (on_gpu) return Precision::kFloat32;
  if (precision != Precision::kAuto) return precision;
  if (!CpuHasNativeBfloat16()) return Precision::kFloat32;
  return CpuPrefersFloat32Refinement() ? Precision::kMixed : Precision::kBfloat16;
}

bool UseBfloat16(Precision precision, bool on_gpu) {
  return ResolvePrecision(precision, on_gpu) != Precision::kFloat32;
}

bool CpuHasNativeBfloat16() {
  static const bool has = [] {
    if (const char* forced = std::getenv("RGM_CPU_BFLOAT16"); forced && *forced) return std::string(forced) != "0";
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line)) {
      if (line.rfind("flags", 0) != 0) continue;
      std::istringstream words(line);
      std::string w;
      while (words >> w) {
        if (w == "avx512_bf16" || w == "amx_bf16") return true;
      }
      return false;
    }
    return false;
  }();
  return has;
}

bool CpuPrefersFloat32Refinement() {
  static const bool prefers = [] {
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    bool intel = false;
    while (std::getline(in, line)) {
      if (line.rfind("vendor_id", 0) == 0) intel = line.find("GenuineIntel") != std::string::npos;
      if (line.rfind("flags", 0) != 0) continue;
      std::istringstream words(line);
      bool bf16 = false, amx = false;
      for (std::string w; words >> w;) {
        bf16 = bf16 || w == "avx512_bf16";
        amx = amx || w == "amx_bf16";
      }
      return intel && bf16 && !amx;
    }
    return false;
  }();
  return prefers;
}

// LibTorch 2.4 made autocast's switches per device type (the CPU ones
// deprecated); the build must work with Debian's 1.13 and a GPU machine's 2.x.
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
#define RGM_AUTOCAST_PER_DEVICE 1
#endif

namespace {
bool CpuAutocastEnabled() {
#ifdef RGM_AUTOCAST_PER_DEVICE
  return at::autocast::is_autocast_enabled(at::kCPU);
#else
  return at::autocast::is_cpu_enabled();
#endif
}

void SetCpuAutocast(bool enabled) {
#ifdef RGM_AUTOCAST_PER_DEVICE
  if (enabled) at::autocast::set_autocast_dtype(at::kCPU, at::kBFloat16);
  at::autocast::set_autocast_enabled(at::kCPU, enabled);
#else
  if (enabled) at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
  at::autocast::set_cpu_enabled(enabled);
#endif
}
}  // namespace

CpuBfloat16Scope::CpuBfloat16Scope(bool enabled) : enabled_(enabled) {
  if (!enabled_) return;
  previous_ = CpuAutocastEnabled();
  SetCpuAutocast(true);
  at::autocast::increment_nesting();
}

CpuBfloat16Scope::~CpuBfloat16Scope() {
  if (!enabled_) return;
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  SetCpuAutocast(previous_);
}

}  // namespace rgm
