// Files that are never seen half-written, and a lock that says who holds it.
#pragma once

#include <string>
#include <utility>

namespace rgm {

// Writes `content` to a temporary file beside `path`, flushes it and renames
// it over `path`: readers see the old file or the new one, never a part.
// Throws UserError naming the file when it cannot be written.
void WriteFileAtomically(const std::string& path, const std::string& content);

// An exclusive lock on `path` (created if needed) for this process's
// lifetime or the object's, whichever ends first: flock(2), so a killed
// holder releases it. The file holds the holder's pid. When another process
// holds it, throws UserError: "`what` is in use by rgm (pid N) ...".
class FileLock {
 public:
  FileLock(const std::string& path, const std::string& what);
  ~FileLock();
  FileLock(FileLock&& other) noexcept : path_(std::move(other.path_)), fd_(other.fd_) { other.fd_ = -1; }
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  std::string path_;
  int fd_ = -1;
};

// The locks of rgm's commands: DATABASE.lock for those that write a
// database, WORKSPACE/.rgm.lock for those that write a workspace.
FileLock LockDatabase(const std::string& database_path);
FileLock LockWorkspace(const std::string& workspace_path);

}  // namespace rgm
