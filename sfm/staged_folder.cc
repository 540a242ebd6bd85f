#include "sfm/staged_folder.h"

#include <fcntl.h>
#include <stdio.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {

StagedFolder::StagedFolder(const std::string& final_path) : final_(fs::path(final_path).lexically_normal().string()) {
  while (final_.size() > 1 && final_.back() == '/') final_.pop_back();
  staged_ = final_ + ".partial";
  std::error_code ec;
  fs::remove_all(staged_, ec);
  if (ec) RGM_USER_ERROR << staged_ << ": cannot clear the folder of an earlier run (" << ec.message() << ")";
  fs::create_directories(staged_, ec);
  if (ec) RGM_USER_ERROR << staged_ << ": cannot create (" << ec.message() << ")";
}

void StagedFolder::Commit() {
  RGM_CHECK(!committed_) << staged_ << " committed twice";
  const std::string previous = final_ + ".previous";
  std::error_code ec;
  if (!fs::exists(final_, ec)) {
    if (std::rename(staged_.c_str(), final_.c_str()) != 0) {
      RGM_USER_ERROR << "cannot move " << staged_ << " to " << final_ << ": " << std::strerror(errno);
    }
    committed_ = true;
    return;
  }
  // One atomic exchange: FINAL is the new folder at every instant after it.
  if (renameat2(AT_FDCWD, staged_.c_str(), AT_FDCWD, final_.c_str(), RENAME_EXCHANGE) == 0) {
    fs::remove_all(previous, ec);
    if (std::rename(staged_.c_str(), previous.c_str()) != 0) {
      LOG_WARN << "the replaced " << final_ << " stays at " << staged_ << ": " << std::strerror(errno);
    }
    committed_ = true;
    return;
  }
  // File systems without the exchange: the old folder aside, then the new in.
  fs::remove_all(previous, ec);
  if (std::rename(final_.c_str(), previous.c_str()) != 0) {
    RGM_USER_ERROR << "cannot move " << final_ << " aside to " << previous << ": " << std::strerror(errno);
  }
  if (std::rename(staged_.c_str(), final_.c_str()) != 0) {
    const int e = errno;
    std::rename(previous.c_str(), final_.c_str());
    RGM_USER_ERROR << "cannot move " << staged_ << " to " << final_ << ": " << std::strerror(e);
  }
  committed_ = true;
}

}  // namespace rgm
