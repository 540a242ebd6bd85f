#include "network/attention_kernels.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "network/simd.h"

namespace rgm {
namespace {

// Exponentials of scores this far below the row's maximum are taken as 0:
// exp(-75) / N stays above float32's smallest normal for rows up to 10^5,
// so no product of the softmax or of the matrix product after it meets a
// subnormal number (each costs a microcode assist on Intel processors,
// 20x slower here on shifted windows, whose masked scores sit 100 below).
constexpr float kZeroBelow = -75.0f;

// The three passes of one row over [begin, end), one element at a time: the
// scalar path, and the vector path's tail. `labels` null: no mask.
template <typename T>
float LoadMasked(const T* v, const int8_t* labels, int8_t own, float masked, int64_t begin, int64_t end, float* buf,
                 float m) {
  for (int64_t j = begin; j < end; ++j) {
    buf[j] = labels && labels[j] != own ? masked : static_cast<float>(v[j]);
    m = std::max(m, buf[j]);
  }
  return m;
}

float ExpInPlace(float* buf, int64_t begin, int64_t end, float m) {
  float s = 0;
  for (int64_t j = begin; j < end; ++j) {
    const float d = buf[j] - m;
    s += buf[j] = d < kZeroBelow ? 0.0f : std::exp(d);
  }
  return s;
}

template <typename T>
void StoreScaled(T* v, const float* buf, int64_t begin, int64_t end, float scale) {
  for (int64_t j = begin; j < end; ++j) v[j] = static_cast<T>(buf[j] * scale);
}

template <typename T>
void SoftmaxRow(T* v, int64_t n, const int8_t* labels, int8_t own, float masked, float* buf) {
  const float m = LoadMasked(v, labels, own, masked, 0, n, buf, -std::numeric_limits<float>::infinity());
  StoreScaled(v, buf, 0, n, 1.0f / ExpInPlace(buf, 0, n, m));
}

template <typename T>
__attribute__((target("avx2,fma"))) void SoftmaxRowAvx2(T* v, int64_t n, const int8_t* labels, int8_t own,
                                                        float masked, float* buf) {
  using namespace simd;
  const int64_t n8 = n / 8 * 8;
  const __m256 masked8 = _mm256_set1_ps(masked);
  const __m256i own8 = _mm256_set1_epi32(own);
  __m256 mv = _mm256_set1_ps(-std::numeric_limits<float>::infinity());
  for (int64_t j = 0; j < n8; j += 8) {
    __m256 x = Load8(v + j);
    if (labels) {
      const __m256i l = _mm256_cvtepi8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(labels + j)));
      x = _mm256_blendv_ps(masked8, x, _mm256_castsi256_ps(_mm256_cmpeq_epi32(l, own8)));
    }
    _mm256_storeu_ps(buf + j, x);
    mv = _mm256_max_ps(mv, x);
  }
  const float m = LoadMasked(v, labels, own, masked, n8, n, buf, Max8(mv));
  const __m256 m8 = _mm256_set1_ps(m);
  const __m256 zero_below = _mm256_set1_ps(kZeroBelow);
  __m256 s8 = _mm256_setzero_ps();
  for (int64_t j = 0; j < n8; j += 8) {
    const __m256 d = _mm256_sub_ps(_mm256_loadu_ps(buf + j), m8);
    const __m256 e = _mm256_and_ps(Exp8(d), _mm256_cmp_ps(d, zero_below, _CMP_GE_OQ));
    _mm256_storeu_ps(buf + j, e);
    s8 = _mm256_add_ps(s8, e);
  }
  const float scale = 1.0f / (Sum8(s8) + ExpInPlace(buf, n8, n, m));
  const __m256 scale8 = _mm256_set1_ps(scale);
  for (int64_t j = 0; j < n8; j += 8) Store8(v + j, _mm256_mul_ps(_mm256_loadu_ps(buf + j), scale8));
  StoreScaled(v, buf, n8, n, scale);
}

template <typename T>
void SoftmaxRows(T* data, int64_t rows, int64_t n, const int8_t* labels, int64_t windows, float masked) {
  const bool avx2 = simd::HasAvx2Fma();
  at::parallel_for(0, rows, std::max<int64_t>(1, 16384 / n), [&](int64_t begin, int64_t end) {
    std::vector<float> buf(n);
    for (int64_t r = begin; r < end; ++r) {
      const int8_t* row_labels = labels ? labels + ((r / n) % windows) * n : nullptr;
      const int8_t own = row_labels ? row_labels[r % n] : 0;
      if (avx2) SoftmaxRowAvx2(data + r * n, n, row_labels, own, masked, buf.data());
      else SoftmaxRow(data + r * n, n, row_labels, own, masked, buf.data());
    }
  });
}

}  // namespace

void SoftmaxRowsInPlaceCpu(torch::Tensor& scores, const torch::Tensor& labels, float masked_score) {
  TORCH_CHECK(scores.device().is_cpu() && scores.is_contiguous() && scores.dim() >= 1,
              "SoftmaxRowsInPlaceCpu: scores must be a contiguous CPU tensor");
  const int64_t n = scores.size(-1), rows = n == 0 ? 0 : scores.numel() / n;
  const int8_t* label_data = nullptr;
  int64_t windows = 1;
  torch::Tensor l;
  if (labels.defined()) {
    l = labels.to(torch::kCPU, torch::kInt8).contiguous();
    TORCH_CHECK(l.dim() == 2 && l.size(1) == n && scores.dim() == 3 && scores.size(1) == n &&
                    scores.size(0) % l.size(0) == 0,
                "SoftmaxRowsInPlaceCpu: labels [K, N] need scores [B*K, N, N]");
    label_data = l.data_ptr<int8_t>();
    windows = l.size(0);
  }
  if (scores.scalar_type() == torch::kBFloat16) {
    SoftmaxRows(scores.data_ptr<c10::BFloat16>(), rows, n, label_data, windows, masked_score);
  } else {
    TORCH_CHECK(scores.scalar_type() == torch::kFloat32, "SoftmaxRowsInPlaceCpu: float32 or bfloat16 scores only");
    SoftmaxRows(scores.data_ptr<float>(), rows, n, label_data, windows, masked_score);
  }
}

}  // namespace rgm
