// The project's one non-cryptographic hash: 64-bit FNV-1a, for checksums of
// weights files, fingerprints of image files and of settings, and cache keys.
// Not for security: it detects accidents (a damaged file, a changed image).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

namespace rgm {

constexpr uint64_t kFnvOffset = 1469598103934665603ull;
constexpr uint64_t kFnvPrime = 1099511628211ull;

// Continues the hash `h` over n bytes.
inline uint64_t Fnv1a(uint64_t h, const void* data, size_t n) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * kFnvPrime;
  return h;
}

// Continues `h` over a string and a separator, so that ("ab", "c") and
// ("a", "bc") hash differently.
inline uint64_t Fnv1aField(uint64_t h, const std::string& s) {
  return (Fnv1a(h, s.data(), s.size()) ^ 0xff) * kFnvPrime;
}

// 16 lower-case hex digits.
inline std::string Hex16(uint64_t value) {
  char s[17];
  std::snprintf(s, sizeof(s), "%016llx", static_cast<unsigned long long>(value));
  return s;
}

}  // namespace rgm
