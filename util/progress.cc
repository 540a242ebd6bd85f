#include "util/progress.h"

#include <unistd.h>

#include <cstdio>
#include <iostream>

#include "util/logging.h"

namespace rgm {

ProgressBar::ProgressBar(std::string label, int64_t total, std::string unit, int64_t start)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      start_(start),
      done_(start),
      is_tty_(isatty(STDERR_FILENO) != 0) {}

ProgressBar::~ProgressBar() {
  if (!finished_ && is_tty_ && done_ > start_) std::cerr << std::endl;
}

void ProgressBar::Advance(int64_t count, const std::string& status) {
  done_ += count;
  if (!status.empty()) status_ = status;
  const double now = timer_.ElapsedSeconds();
  const double interval = is_tty_ ? 0.2 : 10.0;
  if (now - last_draw_ >= interval || (is_tty_ && done_ == total_)) {
    last_draw_ = now;
    Draw(false);
  }
}

void ProgressBar::Draw(bool final_line) {
  if (!LogEnabled(LogLevel::kInfo)) return;
  const double elapsed = timer_.ElapsedSeconds();
  const double rate = elapsed > 0 ? (done_ - start_) / elapsed : 0.0;
  const double left = rate > 0 ? (total_ - done_) / rate : -1.0;
  char line[512];
  const int width = 24;
  const int filled = total_ > 0 ? static_cast<int>(width * done_ / total_) : width;
  std::string bar(filled, '#');
  bar.resize(width, '.');
  if (rate >= 1.0 || rate == 0.0) {
    std::snprintf(line, sizeof(line), "%s [%s] %lld/%lld %s, %.2f %s/s, %s %s", label_.c_str(),
                  bar.c_str(), static_cast<long long>(done_), static_cast<long long>(total_),
                  unit_.c_str(), rate, unit_.c_str(), final_line ? "took" : "left",
                  FormatDuration(final_line ? elapsed : left).c_str());
  } else {
    std::snprintf(line, sizeof(line), "%s [%s] %lld/%lld %s, %.2f s/%s, %s %s", label_.c_str(),
                  bar.c_str(), static_cast<long long>(done_), static_cast<long long>(total_),
                  unit_.c_str(), 1.0 / rate, unit_.c_str(), final_line ? "took" : "left",
                  FormatDuration(final_line ? elapsed : left).c_str());
  }
  std::string text = line;
  if (!status_.empty()) text += "  " + status_;
  if (is_tty_) {
    std::cerr << "\r\033[K" << text << std::flush;
    if (final_line) std::cerr << std::endl;
  } else {
    LogLine(LogLevel::kInfo, text);
  }
}

void ProgressBar::Finish(const std::string& summary) {
  if (finished_) return;
  if (!summary.empty()) status_ = summary;
  Draw(true);
  finished_ = true;
}

}  // namespace rgm
