#include "network/precision.h"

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

namespace {
// What /proc/cpuinfo says of the first processor, read once.
struct CpuFeatures {
  bool intel = false, avx512_bf16 = false, amx_bf16 = false;
};

const CpuFeatures& ThisCpu() {
  static const CpuFeatures cpu = [] {
    CpuFeatures f;
    std::ifstream in("/proc/cpuinfo");
    for (std::string line; std::getline(in, line);) {
      if (line.rfind("vendor_id", 0) == 0) f.intel = line.find("GenuineIntel") != std::string::npos;
      if (line.rfind("flags", 0) != 0) continue;
      std::istringstream words(line);
      for (std::string w; words >> w;) {
        f.avx512_bf16 = f.avx512_bf16 || w == "avx512_bf16";
        f.amx_bf16 = f.amx_bf16 || w == "amx_bf16";
      }
      break;
    }
    return f;
  }();
  return cpu;
}
}  // namespace

bool CpuHasNativeBfloat16() {
  static const bool has = [] {
    if (const char* forced = std::getenv("RGM_CPU_BFLOAT16"); forced && *forced) return std::string(forced) != "0";
    return ThisCpu().avx512_bf16 || ThisCpu().amx_bf16;
  }();
  return has;
}

bool CpuPrefersFloat32Refinement() {
  const CpuFeatures& cpu = ThisCpu();
  return cpu.intel && cpu.avx512_bf16 && !cpu.amx_bf16;
}

bool PrecisionNameIsBfloat16(const std::string& name) {
  for (const auto& [choice, p] : PrecisionChoices()) {
    if (choice == name) return p == Precision::kBfloat16 || p == Precision::kMixed;
  }
  return false;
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
