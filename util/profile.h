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

// Adds the lifetime of the scope to `name` in the global profile. A name
// that begins with "./" continues the innermost scope open on this thread
// ("match/4 dense matching" then "./matcher" is "match/4 dense matching/
// matcher"; without an open scope, "matcher"): a library's sections land
// under whichever step called it. Scopes end in the reverse order of their
// start (std::optional<ProfileScope>::emplace ends the old one first).
class ProfileScope {
 public:
  explicit ProfileScope(const char* name);
  ~ProfileScope();
  ProfileScope(const ProfileScope&) = delete;
  ProfileScope& operator=(const ProfileScope&) = delete;

 private:
  std::string name_;
  size_t depth_;  // its place in this thread's stack of open scopes
  std::chrono::steady_clock::time_point start_;
};

}  // namespace rgm
