// Reduced-precision inference on CPU: bfloat16 where the processor computes
// it natively (AVX512-BF16, AMX), through LibTorch's CPU autocast, for the
// parts of the network that are convolutions, linear layers and attention.
// Flows, coordinates and correlation stay float32.
#pragma once

#include <string>

#include "util/options.h"

namespace rgm {

// --Matcher.precision and rgm train --precision.
enum class Precision {
  kFloat32,
  kBfloat16,  // CPU autocast for the convolutions, linear layers and attention
  // As bfloat16, but the GRU refinement (its convolutions and gates) in
  // float32 at inference: faster where bfloat16 convolutions are slower than
  // float32 ones (CpuPrefersFloat32Refinement).
  kMixed,
  kAuto,  // where the CPU computes bfloat16 natively, mixed or bfloat16 (CpuPrefersFloat32Refinement); else float32
};
const ChoiceTable<Precision>& PrecisionChoices();
// What `precision` means on this machine: auto resolved, and float32 on a
// GPU device (never kAuto).
Precision ResolvePrecision(Precision precision, bool on_gpu);
// Whether `precision` means bfloat16 (or mixed) on this CPU (never on a GPU device).
bool UseBfloat16(Precision precision, bool on_gpu);

// Whether this CPU multiplies bfloat16 natively (avx512_bf16 or amx_bf16 in
// /proc/cpuinfo). Elsewhere bfloat16 is emulated and slower than float32.
// RGM_CPU_BFLOAT16=0 or 1 in the environment overrides the detection: a
// mixed cluster tried on one machine (tests), or a CPU that misreports.
bool CpuHasNativeBfloat16();

// Whether --Matcher.precision auto takes mixed rather than bfloat16 here: on
// Intel processors with avx512_bf16 and no AMX. Measured (BENCHMARKS.md)
// on an Intel Xeon (family 6, model 207) with avx512_bf16, no
// AMX: oneDNN's bfloat16 convolutions of the refinement's widths run at half
// the speed of its float32 ones (its bfloat16 dot product has the float32
// FMA's throughput there), the matrix products at the same speed or faster;
// AMD's Zen 4 and AMX double bfloat16's throughput. A rule of the processor,
// not a timing, so that every run on one machine makes the same matches.
bool CpuPrefersFloat32Refinement();
// Whether a matcher's PrecisionName() runs its network in bfloat16 (bfloat16
// or mixed); false for float32 and for "" (a matcher without the choice).
bool PrecisionNameIsBfloat16(const std::string& name);

// Autocast to bfloat16 on CPU for the lifetime of the scope (when `enabled`);
// the previous state is restored after.
class CpuBfloat16Scope {
 public:
  explicit CpuBfloat16Scope(bool enabled);
  ~CpuBfloat16Scope();
  CpuBfloat16Scope(const CpuBfloat16Scope&) = delete;
  CpuBfloat16Scope& operator=(const CpuBfloat16Scope&) = delete;

 private:
  bool enabled_;
  bool previous_ = false;
};

}  // namespace rgm
