#include "pipeline/match_cache.h"

#include <cstring>
#include <regex>

#include "util/logging.h"

namespace rgm {

SettingsKey SettingsKey::Then(const std::string& more) const {
  return {now + more, legacy.empty() ? std::string() : legacy + more};
}

bool SettingsKey::Matches(const std::string& stored) const {
  return stored == now || (!legacy.empty() && LegacyResultPart(stored) == legacy);
}

bool SettingsKey::Begins(const std::string& stored) const {
  return stored.rfind(now, 0) == 0 || (!legacy.empty() && LegacyResultPart(stored).rfind(legacy, 0) == 0);
}

std::string LegacyResultPart(const std::string& settings) {
  // The matcher's part is everything before the first " | ".
  const size_t bar = settings.find(" | ");
  std::string matcher = settings.substr(0, bar);
  const std::string rest = bar == std::string::npos ? "" : settings.substr(bar);
  static const std::regex old_form(R"(^RGM (\S+) \((?:[^,()]*/)?([^/,()]*)(.*), (?:CPU \d+ threads|CUDA)$)");
  std::smatch m;
  if (!std::regex_match(matcher, m, old_form)) return "";
  return "RGM " + m[1].str() + " (" + m[2].str() + m[3].str() + rest;
}

MatchCache::MatchCache(const std::string& path, SettingsKey settings) : path_(path), settings_(std::move(settings)) {
  if (sqlite3_open(path.c_str(), &db_) != SQLITE_OK) {
    sqlite3_close(db_);
    db_ = nullptr;
    RGM_USER_ERROR << path << ": cannot open the match cache";
  }
  sqlite3_busy_timeout(db_, 10000);
  char* error = nullptr;
  if (sqlite3_exec(db_,
                   "CREATE TABLE IF NOT EXISTS pair_matches (name1 TEXT NOT NULL, name2 TEXT NOT NULL, settings TEXT "
                   "NOT NULL, data BLOB, PRIMARY KEY(name1, name2));"
                   "CREATE TABLE IF NOT EXISTS state (key TEXT PRIMARY KEY NOT NULL, value TEXT);"
                   "CREATE TABLE IF NOT EXISTS images (name TEXT PRIMARY KEY NOT NULL, fingerprint TEXT NOT NULL, "
                   "width INTEGER, height INTEGER);",
                   nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string message = error ? error : "";
    sqlite3_free(error);
    sqlite3_close(db_);
    db_ = nullptr;
    RGM_USER_ERROR << path << ": not a valid match cache (" << message << "); delete it to start over";
  }
}

MatchCache::~MatchCache() {
  if (db_) sqlite3_close(db_);
}

std::optional<std::vector<Correspondence>> MatchCache::Read(const std::string& a, const std::string& b) const {
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, "SELECT settings, data FROM pair_matches WHERE name1=? AND name2=?;", -1, &s, nullptr);
  sqlite3_bind_text(s, 1, a.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, b.c_str(), -1, SQLITE_TRANSIENT);
  std::optional<std::vector<Correspondence>> out;
  if (sqlite3_step(s) == SQLITE_ROW && settings_.Matches(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)))) {
    const int bytes = sqlite3_column_bytes(s, 1);
    std::vector<Correspondence> m(bytes / sizeof(Correspondence));
    if (bytes > 0) std::memcpy(m.data(), sqlite3_column_blob(s, 1), m.size() * sizeof(Correspondence));
    out = std::move(m);
  }
  sqlite3_finalize(s);
  return out;
}

void MatchCache::Write(const std::string& a, const std::string& b, const std::vector<Correspondence>& m) {
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, "INSERT OR REPLACE INTO pair_matches(name1, name2, settings, data) VALUES(?, ?, ?, ?);", -1,
                     &s, nullptr);
  sqlite3_bind_text(s, 1, a.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, b.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 3, settings_.now.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_blob(s, 4, m.data(), static_cast<int>(m.size() * sizeof(Correspondence)), SQLITE_TRANSIENT);
  const int rc = sqlite3_step(s);
  sqlite3_finalize(s);
  if (rc != SQLITE_DONE) RGM_USER_ERROR << path_ << ": cannot write the match cache: " << sqlite3_errmsg(db_);
}

std::optional<MatchCache::ImageRecord> MatchCache::ReadImageRecord(const std::string& name) const {
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, "SELECT fingerprint, width, height FROM images WHERE name=?;", -1, &s, nullptr);
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  std::optional<ImageRecord> out;
  if (sqlite3_step(s) == SQLITE_ROW) {
    out = ImageRecord{reinterpret_cast<const char*>(sqlite3_column_text(s, 0)), sqlite3_column_int(s, 1),
                      sqlite3_column_int(s, 2)};
  }
  sqlite3_finalize(s);
  return out;
}

int MatchCache::UpdateImageRecord(const std::string& name, const ImageRecord& record) {
  const auto old = ReadImageRecord(name);
  if (old && old->fingerprint == record.fingerprint && old->width == record.width && old->height == record.height) {
    return 0;
  }
  Exec("BEGIN;");
  int deleted = 0;
  bool ok = true;
  if (old && old->fingerprint != record.fingerprint) {
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(db_, "DELETE FROM pair_matches WHERE name1=? OR name2=?;", -1, &s, nullptr);
    sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(s, 2, name.c_str(), -1, SQLITE_TRANSIENT);
    ok = sqlite3_step(s) == SQLITE_DONE;
    sqlite3_finalize(s);
    deleted = sqlite3_changes(db_);
  }
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, "INSERT OR REPLACE INTO images(name, fingerprint, width, height) VALUES(?, ?, ?, ?);", -1, &s,
                     nullptr);
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, record.fingerprint.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int(s, 3, record.width);
  sqlite3_bind_int(s, 4, record.height);
  ok = ok && sqlite3_step(s) == SQLITE_DONE;
  sqlite3_finalize(s);
  if (!ok) {
    const std::string m = sqlite3_errmsg(db_);
    Exec("ROLLBACK;");
    RGM_USER_ERROR << path_ << ": cannot write the match cache: " << m;
  }
  Exec("COMMIT;");
  return deleted;
}

std::string MatchCache::ReadState(const std::string& key) const {
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, "SELECT value FROM state WHERE key=?;", -1, &s, nullptr);
  sqlite3_bind_text(s, 1, key.c_str(), -1, SQLITE_TRANSIENT);
  std::string value;
  if (sqlite3_step(s) == SQLITE_ROW && sqlite3_column_text(s, 0)) value = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
  sqlite3_finalize(s);
  return value;
}

void MatchCache::WriteState(const std::string& key, const std::string& value) {
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db_, "INSERT OR REPLACE INTO state(key, value) VALUES(?, ?);", -1, &s, nullptr);
  sqlite3_bind_text(s, 1, key.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, value.c_str(), -1, SQLITE_TRANSIENT);
  const int rc = sqlite3_step(s);
  sqlite3_finalize(s);
  if (rc != SQLITE_DONE) RGM_USER_ERROR << path_ << ": cannot write the match cache: " << sqlite3_errmsg(db_);
}

void MatchCache::Exec(const char* sql) {
  char* error = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string m = error ? error : "";
    sqlite3_free(error);
    RGM_USER_ERROR << path_ << ": cannot write the match cache: " << m;
  }
}

std::string MatchCache::WriteStateOnce(const std::string& key, const std::string& value) {
  Exec("BEGIN IMMEDIATE;");
  std::string held = ReadState(key);
  if (held.empty()) {
    try {
      WriteState(key, value);
    } catch (...) {
      sqlite3_exec(db_, "ROLLBACK;", nullptr, nullptr, nullptr);
      throw;
    }
    held = value;
  }
  Exec("COMMIT;");
  return held;
}

}  // namespace rgm
