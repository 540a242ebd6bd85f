#include "util/logging.h"

#include <chrono>
#include <ctime>
#include <iostream>
#include <mutex>

namespace rgm {
namespace {
constexpr LogLevel kLowestPrinted = LogLevel::kInfo;
std::mutex g_mutex;
}  // namespace

bool LogEnabled(LogLevel level) { return static_cast<int>(level) >= static_cast<int>(kLowestPrinted); }

void LogLine(LogLevel level, const std::string& message) {
  if (!LogEnabled(level)) return;
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  localtime_r(&now, &tm);
  char stamp[16];
  std::strftime(stamp, sizeof(stamp), "%H:%M:%S", &tm);
  const char* tag = level == LogLevel::kError ? " ERROR" : level == LogLevel::kWarning ? " WARN" : "";
  std::lock_guard<std::mutex> lock(g_mutex);
  std::cerr << "[" << stamp << tag << "] " << message << std::endl;
}

}  // namespace rgm
