// SQLite row helpers shared by db/database.cc and db/database_pairs.cc
// (inside the db/ folder only).
#pragma once

#include <sqlite3.h>

#include <Eigen/Core>
#include <cstring>
#include <string>
#include <vector>

#include "db/database.h"
#include "util/logging.h"

namespace rgm {
namespace db_internal {

// Finalises a statement when it goes out of scope.
class Statement {
 public:
  explicit Statement(sqlite3_stmt* stmt) : stmt_(stmt) {}
  ~Statement() { sqlite3_finalize(stmt_); }
  sqlite3_stmt* get() const { return stmt_; }
  operator sqlite3_stmt*() const { return stmt_; }

 private:
  sqlite3_stmt* stmt_;
};

template <typename T>
inline std::vector<T> BlobToVector(sqlite3_stmt* stmt, int column) {
  const int bytes = sqlite3_column_bytes(stmt, column);
  std::vector<T> out(bytes / sizeof(T));
  if (bytes > 0) std::memcpy(out.data(), sqlite3_column_blob(stmt, column), out.size() * sizeof(T));
  return out;
}

inline Eigen::Matrix3d ReadMatrix3(sqlite3_stmt* stmt, int column) {
  const auto v = BlobToVector<double>(stmt, column);
  Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
  if (v.size() == 9) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) m(r, c) = v[r * 3 + c];  // row-major on disk
  }
  return m;
}

// A uint32 (idx1, idx2) match blob as COLMAP stores it.
inline FeatureMatches BlobToMatches(sqlite3_stmt* stmt, int column) {
  const auto data = BlobToVector<uint32_t>(stmt, column);
  FeatureMatches matches(data.size() / 2);
  for (size_t i = 0; i < matches.size(); ++i) matches[i] = {data[2 * i], data[2 * i + 1]};
  return matches;
}

inline std::vector<double> RowMajor(const Eigen::Matrix3d& m) {
  std::vector<double> v(9);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) v[r * 3 + c] = m(r, c);
  return v;
}

// One step of a write; UserError naming the database when it fails.
inline void Step(sqlite3* db, sqlite3_stmt* stmt, const std::string& path) {
  const int rc = sqlite3_step(stmt);
  if (rc != SQLITE_DONE && rc != SQLITE_ROW) RGM_USER_ERROR << path << ": database write failed: " << sqlite3_errmsg(db);
}

}  // namespace db_internal
}  // namespace rgm
