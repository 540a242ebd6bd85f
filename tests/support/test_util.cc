#include "tests/support/test_util.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <sstream>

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

// Every row of every table, in primary-key order, blobs as hex.
std::string DumpDatabase(const std::string& path) {
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK) << path;
  std::ostringstream out;
  for (const char* table : {"cameras", "images", "keypoints", "descriptors", "matches", "two_view_geometries"}) {
    out << "# " << table << "\n";
    sqlite3_stmt* s = nullptr;
    const std::string sql = std::string("SELECT * FROM ") + table + " ORDER BY 1;";
    EXPECT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr), SQLITE_OK) << sql;
    while (sqlite3_step(s) == SQLITE_ROW) {
      for (int c = 0; c < sqlite3_column_count(s); ++c) {
        if (sqlite3_column_type(s, c) == SQLITE_BLOB) {
          const auto* b = static_cast<const unsigned char*>(sqlite3_column_blob(s, c));
          static const char* hex = "0123456789abcdef";
          for (int i = 0; i < sqlite3_column_bytes(s, c); ++i) out << hex[b[i] >> 4] << hex[b[i] & 15];
        } else if (const auto* t = sqlite3_column_text(s, c)) {
          out << t;
        }
        out << "|";
      }
      out << "\n";
    }
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  return out.str();
}

int SpawnRgm(const std::vector<std::string>& arguments, const std::string& log_path) {
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid != 0) return pid;
  if (!freopen(log_path.c_str(), "w", stdout)) _exit(126);
  dup2(fileno(stdout), fileno(stderr));
  std::vector<std::string> argv_s = {RGM_BINARY};
  argv_s.insert(argv_s.end(), arguments.begin(), arguments.end());
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  execv(RGM_BINARY, argv.data());
  _exit(127);
}

}  // namespace rgm::testing
