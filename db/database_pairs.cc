// Database: matches and two-view geometries (pair rows under pair_id).
#include <Eigen/Core>

#include "db/database.h"
#include "db/sqlite_rows.h"
#include "util/logging.h"

namespace rgm {

using db_internal::Statement;
using db_internal::BlobToVector;
using db_internal::ReadMatrix3;
using db_internal::BlobToMatches;
using db_internal::RowMajor;
using db_internal::Step;

// ---- matches ----

void Database::WriteMatches(int64_t image_id1, int64_t image_id2, const FeatureMatches& matches) {
  RGM_CHECK(image_id1 != image_id2) << "matches of an image with itself";
  FeatureMatches ordered = matches;
  if (image_id1 > image_id2) {
    for (auto& m : ordered) std::swap(m[0], m[1]);
  }
  Statement s(PreparePair("INSERT OR REPLACE INTO matches(pair_id, rows, cols, data) VALUES(?, ?, 2, ?);", image_id1,
                          image_id2));
  sqlite3_bind_int64(s, 2, static_cast<int64_t>(ordered.size()));
  sqlite3_bind_blob(s, 3, ordered.data(), static_cast<int>(ordered.size() * sizeof(uint32_t) * 2), SQLITE_TRANSIENT);
  Step(db_, s, path_);
}

bool Database::ExistsPairRow(const char* table, int64_t image_id1, int64_t image_id2) const {
  return CountRows(std::string("SELECT COUNT(*) FROM ") + table +
                   " WHERE pair_id=" + std::to_string(ImagePairToPairId(image_id1, image_id2)) + ";") > 0;
}

bool Database::ExistsMatches(int64_t image_id1, int64_t image_id2) const {
  return ExistsPairRow("matches", image_id1, image_id2);
}

FeatureMatches Database::ReadMatches(int64_t image_id1, int64_t image_id2) const {
  Statement s(PreparePair("SELECT rows, cols, data FROM matches WHERE pair_id=?;", image_id1, image_id2));
  FeatureMatches matches;
  if (sqlite3_step(s) != SQLITE_ROW) return matches;
  matches = BlobToMatches(s, 2);
  if (image_id1 > image_id2) {
    for (auto& m : matches) std::swap(m[0], m[1]);
  }
  return matches;
}

std::vector<std::pair<int64_t, int64_t>> Database::ReadPairs(const char* sql) const {
  Statement s(Prepare(sql));
  std::vector<std::pair<int64_t, int64_t>> pairs;
  while (sqlite3_step(s) == SQLITE_ROW) pairs.push_back(PairIdToImagePair(sqlite3_column_int64(s, 0)));
  return pairs;
}

std::map<std::pair<int64_t, int64_t>, int64_t> Database::ReadPairCounts(const char* sql) const {
  Statement s(Prepare(sql));
  std::map<std::pair<int64_t, int64_t>, int64_t> counts;
  while (sqlite3_step(s) == SQLITE_ROW) counts[PairIdToImagePair(sqlite3_column_int64(s, 0))] = sqlite3_column_int64(s, 1);
  return counts;
}

std::map<std::pair<int64_t, int64_t>, int64_t> Database::ReadMatchCounts() const {
  return ReadPairCounts("SELECT pair_id, rows FROM matches WHERE rows > 0;");
}

std::map<std::pair<int64_t, int64_t>, int64_t> Database::ReadInlierCounts() const {
  return ReadPairCounts("SELECT pair_id, rows FROM two_view_geometries WHERE rows > 0;");
}

std::vector<std::pair<int64_t, int64_t>> Database::ReadMatchedPairs() const {
  return ReadPairs("SELECT pair_id FROM matches WHERE rows > 0 ORDER BY pair_id;");
}

int64_t Database::NumMatchedPairs() const { return CountRows("SELECT COUNT(*) FROM matches WHERE rows > 0;"); }

void Database::ClearMatches() { Execute("DELETE FROM matches;"); }

// ---- two-view geometries ----

void Database::WriteTwoViewGeometry(int64_t image_id1, int64_t image_id2, const TwoViewGeometry& geometry) {
  RGM_CHECK(image_id1 != image_id2) << "two-view geometry of an image with itself";
  const TwoViewGeometry g = image_id1 > image_id2 ? geometry.Inverted() : geometry;
  Statement s(PreparePair("INSERT OR REPLACE INTO two_view_geometries(pair_id, rows, cols, data, config, F, E, H, "
                          "qvec, tvec) VALUES(?, ?, 2, ?, ?, ?, ?, ?, ?, ?);",
                          image_id1, image_id2));
  sqlite3_bind_int64(s, 2, static_cast<int64_t>(g.inlier_matches.size()));
  sqlite3_bind_blob(s, 3, g.inlier_matches.data(), static_cast<int>(g.inlier_matches.size() * sizeof(uint32_t) * 2),
                    SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 4, g.config);
  if (schema().null_unset_geometry) {
    // COLMAP 4: NULL for what is not set (a zero matrix, the identity pose),
    // which it would otherwise read as a real zero matrix or pose.
    int column = 5;
    for (const Eigen::Matrix3d* m : {&g.F, &g.E, &g.H}) {
      const auto v = RowMajor(*m);
      if (g.inlier_matches.empty() || m->isZero(0)) sqlite3_bind_null(s, column);
      else sqlite3_bind_blob(s, column, v.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
      ++column;
    }
    const bool identity = g.qvec == Eigen::Vector4d(1, 0, 0, 0) && g.tvec.isZero(0);
    if (g.inlier_matches.empty() || identity || g.qvec.isZero(0)) {
      sqlite3_bind_null(s, 8);
      sqlite3_bind_null(s, 9);
    } else {
      sqlite3_bind_blob(s, 8, g.qvec.data(), 4 * sizeof(double), SQLITE_TRANSIENT);
      sqlite3_bind_blob(s, 9, g.tvec.data(), 3 * sizeof(double), SQLITE_TRANSIENT);
    }
  } else if (!g.inlier_matches.empty()) {
    const auto F = RowMajor(g.F), E = RowMajor(g.E), H = RowMajor(g.H);
    sqlite3_bind_blob(s, 5, F.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 6, E.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 7, H.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 8, g.qvec.data(), 4 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 9, g.tvec.data(), 3 * sizeof(double), SQLITE_TRANSIENT);
  } else {
    // As COLMAP 3: empty blobs when there are no inliers.
    for (int i = 5; i <= 9; ++i) sqlite3_bind_blob(s, i, "", 0, SQLITE_TRANSIENT);
  }
  Step(db_, s, path_);
}

bool Database::ExistsTwoViewGeometry(int64_t image_id1, int64_t image_id2) const {
  return ExistsPairRow("two_view_geometries", image_id1, image_id2);
}

TwoViewGeometry Database::ReadTwoViewGeometry(int64_t image_id1, int64_t image_id2) const {
  Statement s(PreparePair("SELECT rows, cols, data, config, F, E, H, qvec, tvec FROM two_view_geometries WHERE pair_id=?;",
                          image_id1, image_id2));
  TwoViewGeometry g;
  if (sqlite3_step(s) != SQLITE_ROW) return g;
  g.inlier_matches = BlobToMatches(s, 2);
  g.config = static_cast<int>(sqlite3_column_int64(s, 3));
  g.F = ReadMatrix3(s, 4);
  g.E = ReadMatrix3(s, 5);
  g.H = ReadMatrix3(s, 6);
  const auto q = BlobToVector<double>(s, 7), t = BlobToVector<double>(s, 8);
  if (q.size() == 4) g.qvec = Eigen::Vector4d(q[0], q[1], q[2], q[3]);
  if (t.size() == 3) g.tvec = Eigen::Vector3d(t[0], t[1], t[2]);
  return image_id1 > image_id2 ? g.Inverted() : g;
}

std::vector<std::pair<int64_t, int64_t>> Database::ReadTwoViewGeometryPairs() const {
  return ReadPairs("SELECT pair_id FROM two_view_geometries ORDER BY pair_id;");
}

int64_t Database::NumVerifiedPairs() const { return CountRows("SELECT COUNT(*) FROM two_view_geometries WHERE rows > 0;"); }

void Database::ClearTwoViewGeometries() { Execute("DELETE FROM two_view_geometries;"); }

}  // namespace rgm
