// A progress bar for long work: done/total, rate, time left, and a free-form
// status (a loss, a pair name). Redraws in place on a terminal, prints a line
// every few seconds otherwise (logs, CI).
#pragma once

#include <cstdint>
#include <string>

#include "util/timer.h"

namespace rgm {

class ProgressBar {
 public:
  // `label` names the work ("matching"), `unit` the items ("pairs").
  ProgressBar(std::string label, int64_t total, std::string unit, int64_t start = 0);
  ~ProgressBar();

  // Marks `count` more items done and redraws when due.
  void Advance(int64_t count = 1, const std::string& status = "");
  // Prints the final line: total done, elapsed time and mean rate.
  void Finish(const std::string& summary = "");
  double ElapsedSeconds() const { return timer_.ElapsedSeconds(); }

 private:
  void Draw(bool final_line);

  std::string label_;
  std::string unit_;
  int64_t total_;
  int64_t start_;
  int64_t done_;
  std::string status_;
  Timer timer_;
  double last_draw_ = -1e9;
  bool is_tty_;
  bool finished_ = false;
};

}  // namespace rgm
