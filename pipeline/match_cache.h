// Raw per-pair dense matches, kept in an SQLite file beside the database so
// that a rerun after a crash resumes from the pairs already matched. Each
// pair is one row written in its own transaction; rows remember the settings
// they were made with (a SettingsKey) and are ignored when those change. The file also records each
// image's content fingerprint: when an image changes, its pairs are
// forgotten, so a replaced photograph is matched again.
#pragma once

#include <sqlite3.h>

#include <optional>
#include <string>
#include <vector>

#include "util/correspondence.h"

namespace rgm {

// What a cache row, a shard file or the "keypoints written by" record was
// made with: the matcher's Fingerprint() and the stage's result-changing
// options. `legacy` is the same with the matcher's Describe() in place of
// its fingerprint, as rgm wrote before fingerprints existed, normalized by
// LegacyResultPart: records of those runs are accepted where the
// result-changing part is the same (the model file's name and training
// step, resolution, iterations, certainty, precision, the stage options).
struct SettingsKey {
  std::string now;
  std::string legacy;  // "" when the matcher's description has no legacy form
  // The key with `more` appended to both forms.
  SettingsKey Then(const std::string& more) const;
  bool Matches(const std::string& stored) const;
  // Whether `stored` begins with this key.
  bool Begins(const std::string& stored) const;
};
// A settings string of the old form ("RGM <preset> (<path>[, <label>]), ...,
// CPU <n> threads | ..."), the model's folder and the thread count or device
// left out; "" for a string of any other form.
std::string LegacyResultPart(const std::string& settings);

class MatchCache {
 public:
  MatchCache(const std::string& path, SettingsKey settings);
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
  // Writes `value` under `key` unless one is there already, atomically
  // against other processes (shards starting at once). Returns the value
  // the file holds afterwards.
  std::string WriteStateOnce(const std::string& key, const std::string& value);
  const std::string& path() const { return path_; }

 private:
  // Runs `sql`; a UserError naming the file when it fails.
  void Exec(const char* sql);

  std::string path_;
  SettingsKey settings_;
  sqlite3* db_ = nullptr;
};

}  // namespace rgm
