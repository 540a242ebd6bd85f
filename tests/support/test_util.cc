#include "tests/support/test_util.h"

#include <array>
#include <cstdio>
#include <filesystem>
#include <random>
#include <sstream>

namespace fs = std::filesystem;

namespace rgm::testing {

TempDir::TempDir() {
  std::random_device rd;
  path_ = (fs::temp_directory_path() / ("rgm_test_" + std::to_string(rd()) + std::to_string(rd()))).string();
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

CommandResult RunCommand(const std::string& command_line) {
  CommandResult r;
  FILE* pipe = popen((command_line + " 2>&1").c_str(), "r");
  if (!pipe) return r;
  std::array<char, 4096> buf;
  while (fgets(buf.data(), buf.size(), pipe)) r.output += buf.data();
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

CommandResult RunRgm(const std::string& arguments) { return RunCommand(std::string(RGM_BINARY) + " " + arguments); }

int CountErrorLines(const std::string& output) {
  std::istringstream s(output);
  std::string line;
  int n = 0;
  while (std::getline(s, line)) {
    if (line.find("error:") != std::string::npos) ++n;
  }
  return n;
}

}  // namespace rgm::testing
