// Wall time accumulated per named section of a run ("match/network/pyramid"),
// for the stage-by-stage profile that `rgm reconstruct` and `rgm match` log
// and write into report.json. Always on: a scope costs one clock read at
// each end and one locked map update, negligible beside what it measures.
// On CUDA the network's sections measure launches, not kernels.
#pragma once

#include <chrono>
#include <map>
#include <mutex>
#include <string>
#include <vector>

namespace rgm {

struct ProfileEntry {
  std::string name;
  int64_t calls = 0;
  double seconds = 0;
};

class Profile {
 public:
  // The process-wide profile.
  static Profile& Global();
  void Add(const std::string& name, double seconds);
  void Reset();
  // Entries sorted by name, so that a section's children follow it.
  std::vector<ProfileEntry> Entries() const;
  // An aligned table (section, calls, seconds, ms per call, share of `total`).
  std::string Table(double total_seconds) const;
  // A JSON object {"section": {"calls": n, "seconds": s}, ...}.
  std::string Json() const;

 private:
  mutable std::mutex mutex_;
  std::map<std::string, ProfileEntry> entries_;
};

// Adds the lifetime of the scope to `name` in the global profile.
class ProfileScope {
 public:
  explicit ProfileScope(const char* name) : name_(name), start_(std::chrono::steady_clock::now()) {}
  ~ProfileScope();
  ProfileScope(const ProfileScope&) = delete;
  ProfileScope& operator=(const ProfileScope&) = delete;

 private:
  const char* name_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace rgm
