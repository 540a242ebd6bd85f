// Raw per-pair dense matches, kept in an SQLite file beside the database so
// that a rerun after a crash resumes from the pairs already matched. Each
// pair is one row written in its own transaction; rows remember the matcher
// settings and are ignored when those change. The file also records each
// image's content fingerprint: when an image changes, its pairs are
// forgotten, so a replaced photograph is matched again.
#pragma once

#include <sqlite3.h>

#include <optional>
#include <string>
#include <vector>

#include "util/correspondence.h"

namespace rgm {

class MatchCache {
 public:
  MatchCache(const std::string& path, std::string settings);
  ~MatchCache();
  MatchCache(const MatchCache&) = delete;
  MatchCache& operator=(const MatchCache&) = delete;

  std::optional<std::vector<Correspondence>> Read(const std::string& name1, const std::string& name2) const;
  void Write(const std::string& name1, const std::string& name2, const std::vector<Correspondence>& matches);
  // What the cache last saw of an image file.
  struct ImageRecord {
    std::string fingerprint;  // FileFingerprint
    int width = 0, height = 0;
  };
  std::optional<ImageRecord> ReadImageRecord(const std::string& name) const;
  // Records an image; when it had another fingerprint, its pairs' rows are
  // deleted in the same transaction. Returns the number of rows deleted.
  int UpdateImageRecord(const std::string& name, const ImageRecord& record);

  // Free-form state ("merged" fingerprint of the keypoints written).
  std::string ReadState(const std::string& key) const;
  void WriteState(const std::string& key, const std::string& value);

 private:
  std::string path_;
  std::string settings_;
  sqlite3* db_ = nullptr;
};

}  // namespace rgm
