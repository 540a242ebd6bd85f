#include "util/files.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "util/logging.h"

namespace rgm {

void WriteFileAtomically(const std::string& path, const std::string& content) {
  const std::string tmp = path + ".tmp" + std::to_string(getpid());
  const int fd = open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) RGM_USER_ERROR << path << ": cannot write (" << std::strerror(errno) << ")";
  size_t written = 0;
  while (written < content.size()) {
    const ssize_t n = write(fd, content.data() + written, content.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int e = errno;
      close(fd);
      unlink(tmp.c_str());
      RGM_USER_ERROR << path << ": cannot write (" << std::strerror(e) << ")";
    }
    written += static_cast<size_t>(n);
  }
  const bool synced = fsync(fd) == 0;
  close(fd);
  if (!synced || std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    unlink(tmp.c_str());
    RGM_USER_ERROR << path << ": cannot write (" << std::strerror(e) << ")";
  }
}

FileLock::FileLock(const std::string& path, const std::string& what) : path_(path) {
  fd_ = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) RGM_USER_ERROR << path << ": cannot create the lock file for " << what << " (" << std::strerror(errno) << ")";
  if (flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    char buf[32] = {0};
    const ssize_t n = pread(fd_, buf, sizeof(buf) - 1, 0);
    close(fd_);
    fd_ = -1;
    if (e != EWOULDBLOCK) RGM_USER_ERROR << path << ": cannot lock " << what << " (" << std::strerror(e) << ")";
    const std::string holder = n > 0 ? std::string(buf, static_cast<size_t>(n)) : "?";
    RGM_USER_ERROR << what << " is in use by another rgm (pid " << holder.substr(0, holder.find('\n'))
                   << ", lock file " << path << "); wait for it to finish or stop it";
  }
  const std::string pid = std::to_string(getpid()) + "\n";
  if (ftruncate(fd_, 0) != 0 || pwrite(fd_, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size())) {
    LOG_WARN << path << ": cannot record the pid in the lock file";
  }
}

FileLock::~FileLock() {
  if (fd_ < 0) return;
  // The file stays: removing it would race with a process about to lock it.
  flock(fd_, LOCK_UN);
  close(fd_);
}

FileLock LockDatabase(const std::string& database_path) {
  return FileLock(database_path + ".lock", "database " + database_path);
}

FileLock LockWorkspace(const std::string& workspace_path) {
  return FileLock((std::filesystem::path(workspace_path) / ".rgm.lock").string(), "workspace " + workspace_path);
}

}  // namespace rgm
