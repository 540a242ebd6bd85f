#include "tests/support/test_util.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <sstream>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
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
  if (std::getenv("RGM_TEST_KEEP_TEMP")) {  // for a failure's files
    std::fprintf(stderr, "kept %s\n", path_.c_str());
    return;
  }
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

namespace {

// Little-endian TIFF fields.
void Put16(std::string* out, uint32_t v) { out->append({char(v & 255), char(v >> 8 & 255)}); }
void Put32(std::string* out, uint32_t v) {
  Put16(out, v & 0xffff);
  Put16(out, v >> 16);
}
// One IFD entry: tag, type (1 byte, 2 ascii, 4 long, 5 rational), count, value or offset.
void Entry(std::string* out, uint16_t tag, uint16_t type, uint32_t count, uint32_t value) {
  Put16(out, tag);
  Put16(out, type);
  Put32(out, count);
  Put32(out, value);
}
void Rational(std::string* out, double value, uint32_t denominator) {
  Put32(out, static_cast<uint32_t>(std::llround(value * denominator)));
  Put32(out, denominator);
}
// Degrees, minutes, seconds (seconds to 1/1000).
void Dms(std::string* out, double degrees) {
  degrees = std::fabs(degrees);
  const double d = std::floor(degrees), m = std::floor((degrees - d) * 60), sec = ((degrees - d) * 60 - m) * 60;
  Rational(out, d, 1);
  Rational(out, m, 1);
  Rational(out, sec, 1000);
}

// `jpeg` with an APP1 Exif block of `tiff` right after its start-of-image marker, to `path`.
void WriteJpegWithExif(const std::string& path, const std::string& jpeg, const std::string& tiff) {
  const std::string exif = std::string("Exif\0\0", 6) + tiff;
  std::string app1 = "\xff\xe1";
  app1.push_back(static_cast<char>((exif.size() + 2) >> 8));
  app1.push_back(static_cast<char>((exif.size() + 2) & 255));
  std::ofstream out(path, std::ios::binary);
  out << jpeg.substr(0, 2) << app1 << exif << jpeg.substr(2);
}

}  // namespace

void WriteJpegWithGps(const std::string& path, const std::string& jpeg, double latitude, double longitude,
                      double altitude) {
  // TIFF header, IFD0 (one entry: the GPS IFD at 26), the GPS IFD (6
  // entries, 78 bytes), then its rationals from offset 104.
  std::string tiff = "II*";
  tiff.push_back(0);
  Put32(&tiff, 8);
  Put16(&tiff, 1);
  Entry(&tiff, 0x8825, 4, 1, 26);
  Put32(&tiff, 0);
  Put16(&tiff, 6);
  const uint32_t data = 26 + 2 + 6 * 12 + 4;
  Entry(&tiff, 1, 2, 2, latitude < 0 ? 'S' : 'N');
  Entry(&tiff, 2, 5, 3, data);
  Entry(&tiff, 3, 2, 2, longitude < 0 ? 'W' : 'E');
  Entry(&tiff, 4, 5, 3, data + 24);
  Entry(&tiff, 5, 1, 1, altitude < 0 ? 1 : 0);
  Entry(&tiff, 6, 5, 1, data + 48);
  Put32(&tiff, 0);
  Dms(&tiff, latitude);
  Dms(&tiff, longitude);
  Rational(&tiff, std::fabs(altitude), 100);
  WriteJpegWithExif(path, jpeg, tiff);
}

void WriteJpegWithFocal35(const std::string& path, const std::string& jpeg, int focal_35mm) {
  // TIFF header, IFD0 (one entry: the Exif IFD at 26), the Exif IFD (one
  // entry: FocalLengthIn35mmFilm, a SHORT).
  std::string tiff = "II*";
  tiff.push_back(0);
  Put32(&tiff, 8);
  Put16(&tiff, 1);
  Entry(&tiff, 0x8769, 4, 1, 26);
  Put32(&tiff, 0);
  Put16(&tiff, 1);
  Entry(&tiff, 0xa405, 3, 1, static_cast<uint32_t>(focal_35mm));
  Put32(&tiff, 0);
  WriteJpegWithExif(path, jpeg, tiff);
}

std::string SchemaText(const std::string& path) {
  sqlite3* db = nullptr;
  sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  std::string text;
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, "SELECT sql FROM sqlite_master WHERE sql IS NOT NULL AND name != 'sqlite_sequence' "
                         "ORDER BY rowid;", -1, &s, nullptr);
  while (sqlite3_step(s) == SQLITE_ROW) text += std::string(reinterpret_cast<const char*>(sqlite3_column_text(s, 0))) + ";\n";
  sqlite3_finalize(s);
  sqlite3_prepare_v2(db, "PRAGMA user_version;", -1, &s, nullptr);
  sqlite3_step(s);
  text += "PRAGMA user_version = " + std::to_string(sqlite3_column_int(s, 0)) + ";\n";
  sqlite3_finalize(s);
  sqlite3_close(db);
  return text;
}

std::string ReadFileText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

}  // namespace rgm::testing
