#include "util/profile.h"

#include <cstdio>
#include <sstream>

namespace rgm {

Profile& Profile::Global() {
  static Profile profile;
  return profile;
}

void Profile::Add(const std::string& name, double seconds) {
  std::lock_guard<std::mutex> lock(mutex_);
  ProfileEntry& e = entries_[name];
  e.name = name;
  ++e.calls;
  e.seconds += seconds;
}

void Profile::Reset() {
  std::lock_guard<std::mutex> lock(mutex_);
  entries_.clear();
}

std::vector<ProfileEntry> Profile::Entries() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<ProfileEntry> out;
  for (const auto& [name, e] : entries_) out.push_back(e);
  return out;
}

std::string Profile::Table(double total_seconds) const {
  std::ostringstream out;
  char line[256];
  std::snprintf(line, sizeof(line), "%-44s %8s %10s %12s %7s\n", "section", "calls", "seconds", "ms per call", "share");
  out << line;
  for (const ProfileEntry& e : Entries()) {
    // Children indented under their parent ("a/b/c" -> two levels).
    int depth = 0;
    for (char c : e.name) depth += c == '/';
    const std::string label = std::string(2 * depth, ' ') + e.name.substr(e.name.rfind('/') + 1);
    std::snprintf(line, sizeof(line), "%-44s %8lld %10.2f %12.1f %6.1f%%\n", label.c_str(),
                  static_cast<long long>(e.calls), e.seconds, 1e3 * e.seconds / std::max<int64_t>(e.calls, 1),
                  total_seconds > 0 ? 100.0 * e.seconds / total_seconds : 0.0);
    out << line;
  }
  return out.str();
}

std::string Profile::Json() const {
  std::ostringstream out;
  out << "{";
  bool first = true;
  for (const ProfileEntry& e : Entries()) {
    out << (first ? "" : ", ") << "\"" << e.name << "\": {\"calls\": " << e.calls << ", \"seconds\": " << e.seconds
        << "}";
    first = false;
  }
  out << "}";
  return out.str();
}

namespace {
// The names of the scopes open on this thread, outermost first.
thread_local std::vector<std::string> open_scopes;
}  // namespace

ProfileScope::ProfileScope(const char* name) : depth_(open_scopes.size()), start_(std::chrono::steady_clock::now()) {
  if (name[0] == '.' && name[1] == '/') {
    name_ = open_scopes.empty() ? std::string(name + 2) : open_scopes.back() + "/" + (name + 2);
  } else {
    name_ = name;
  }
  open_scopes.push_back(name_);
}

ProfileScope::~ProfileScope() {
  Profile::Global().Add(name_, std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count());
  // Its entry and any left by scopes it outlived.
  if (depth_ < open_scopes.size()) open_scopes.resize(depth_);
}

}  // namespace rgm
