// Helpers for tests: temporary folders and running the rgm binary.
#pragma once

#include <string>
#include <vector>

namespace rgm::testing {

// A fresh folder under the system temp dir, removed by the destructor.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr together
};

// Runs a shell command line, capturing its output.
CommandResult RunCommand(const std::string& command_line);
// Runs the rgm binary under test with the given arguments.
CommandResult RunRgm(const std::string& arguments);

// Starts the rgm binary with `arguments` in the background, its stdout and
// stderr into `log_path`; returns its pid (for waitpid / kill), or -1.
int SpawnRgm(const std::vector<std::string>& arguments, const std::string& log_path);

// Every row of every table of a COLMAP database, in primary-key order,
// blobs as hex: two databases are equal when their dumps are.
std::string DumpDatabase(const std::string& path);

// `jpeg` (a JPEG file's bytes) with an EXIF block carrying a GPS position:
// degrees, minutes and seconds of latitude and longitude (south and west when
// negative) and the altitude (below sea level when negative), as cameras
// write them. Written to `path`.
void WriteJpegWithGps(const std::string& path, const std::string& jpeg, double latitude, double longitude,
                      double altitude);

// `jpeg` with an EXIF block carrying FocalLengthIn35mmFilm, to `path`.
void WriteJpegWithFocal35(const std::string& path, const std::string& jpeg, int focal_35mm);

// A database's schema as text: sqlite_master's statements in order
// (SQLite's own tables and indexes left out) and its user_version, as the
// fixtures of tests/db/schemas/ hold them.
std::string SchemaText(const std::string& path);

// A file's whole content ("" when it cannot be read).
std::string ReadFileText(const std::string& path);

// Lines of the output that are not progress or log lines (start with "[").
int CountErrorLines(const std::string& output);

}  // namespace rgm::testing
