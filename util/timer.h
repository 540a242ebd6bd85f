// Wall-clock timer.
#pragma once

#include <chrono>
#include <string>

namespace rgm {

class Timer {
 public:
  Timer() { Restart(); }
  void Restart() { start_ = std::chrono::steady_clock::now(); }
  // Seconds since construction or the last Restart().
  double ElapsedSeconds() const;

 private:
  std::chrono::steady_clock::time_point start_;
};

// "1h02m", "3m05s", "12.3s".
std::string FormatDuration(double seconds);

}  // namespace rgm
