// Logging and checks.
//
// User errors (a bad file, a bad flag) are reported by throwing rgm::UserError
// with one clear message; the program prints it and exits non-zero.
// Programmer errors are RGM_CHECK failures, which throw std::logic_error
// naming the file and line.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace rgm {

// An error caused by the user's input: printed as one line, exit code 1.
class UserError : public std::runtime_error {
 public:
  explicit UserError(const std::string& message) : std::runtime_error(message) {}
};

enum class LogLevel { kInfo = 0, kWarning = 1, kError = 2 };

// Whether lines of `level` are printed (every level from kInfo on).
bool LogEnabled(LogLevel level);
// Prints "[HH:MM:SS] message" to stderr.
void LogLine(LogLevel level, const std::string& message);

namespace internal {
class LogStream {
 public:
  explicit LogStream(LogLevel level) : level_(level) {}
  ~LogStream() { LogLine(level_, stream_.str()); }
  template <typename T>
  LogStream& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};

// Collects a message and throws it as an Error when the statement ends.
template <typename Error>
class ThrowingStream {
 public:
  ThrowingStream() = default;
  ThrowingStream(const char* condition, const char* file, int line) {
    stream_ << "Check failed: " << condition << " (" << file << ":" << line << ") ";
  }
  [[noreturn]] ~ThrowingStream() noexcept(false) { throw Error(stream_.str()); }
  template <typename T>
  ThrowingStream& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }

 private:
  std::ostringstream stream_;
};
using CheckStream = ThrowingStream<std::logic_error>;
using UserErrorStream = ThrowingStream<UserError>;

}  // namespace internal

}  // namespace rgm

#define LOG_INFO ::rgm::internal::LogStream(::rgm::LogLevel::kInfo)
#define LOG_WARN ::rgm::internal::LogStream(::rgm::LogLevel::kWarning)

// Throws std::logic_error when the condition is false (programmer error).
#define RGM_CHECK(cond) \
  if (cond) {           \
  } else                \
    ::rgm::internal::CheckStream(#cond, __FILE__, __LINE__)

// Throws rgm::UserError with the streamed message.
#define RGM_USER_ERROR ::rgm::internal::UserErrorStream()
