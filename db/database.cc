#include "db/database.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cstring>
#include <filesystem>

#include "util/logging.h"

namespace rgm {
namespace {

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
std::vector<T> BlobToVector(sqlite3_stmt* stmt, int column) {
  const int bytes = sqlite3_column_bytes(stmt, column);
  std::vector<T> out(bytes / sizeof(T));
  if (bytes > 0) std::memcpy(out.data(), sqlite3_column_blob(stmt, column), out.size() * sizeof(T));
  return out;
}

Eigen::Matrix3d ReadMatrix3(sqlite3_stmt* stmt, int column) {
  const auto v = BlobToVector<double>(stmt, column);
  Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
  if (v.size() == 9) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) m(r, c) = v[r * 3 + c];  // row-major on disk
  }
  return m;
}

// A uint32 (idx1, idx2) match blob as COLMAP stores it.
FeatureMatches BlobToMatches(sqlite3_stmt* stmt, int column) {
  const auto data = BlobToVector<uint32_t>(stmt, column);
  FeatureMatches matches(data.size() / 2);
  for (size_t i = 0; i < matches.size(); ++i) matches[i] = {data[2 * i], data[2 * i + 1]};
  return matches;
}

std::vector<double> RowMajor(const Eigen::Matrix3d& m) {
  std::vector<double> v(9);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) v[r * 3 + c] = m(r, c);
  return v;
}

}  // namespace

const std::vector<std::string>& Colmap38Schema() {
  static const std::vector<std::string> schema = {
      "CREATE TABLE IF NOT EXISTS cameras   (camera_id            INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,    model                INTEGER                             NOT NULL,    width                INTEGER                             NOT NULL,    height               INTEGER                             NOT NULL,    params               BLOB,    prior_focal_length   INTEGER                             NOT NULL);",
      "CREATE TABLE IF NOT EXISTS images   (image_id   INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,    name       TEXT                                NOT NULL UNIQUE,    camera_id  INTEGER                             NOT NULL,    prior_qw   REAL,    prior_qx   REAL,    prior_qy   REAL,    prior_qz   REAL,    prior_tx   REAL,    prior_ty   REAL,    prior_tz   REAL,CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));",
      "CREATE UNIQUE INDEX IF NOT EXISTS index_name ON images(name);",
      "CREATE TABLE IF NOT EXISTS keypoints   (image_id  INTEGER  PRIMARY KEY  NOT NULL,    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,    data      BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);",
      "CREATE TABLE IF NOT EXISTS descriptors   (image_id  INTEGER  PRIMARY KEY  NOT NULL,    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,    data      BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);",
      "CREATE TABLE IF NOT EXISTS matches   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,    data     BLOB);",
      "CREATE TABLE IF NOT EXISTS two_view_geometries   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,    data     BLOB,    config   INTEGER               NOT NULL,    F        BLOB,    E        BLOB,    H        BLOB,    qvec     BLOB,    tvec     BLOB);",
  };
  return schema;
}

const char* TwoViewConfigName(int config) {
  static const char* names[] = {"UNDEFINED", "DEGENERATE", "CALIBRATED", "UNCALIBRATED", "PLANAR",
                                "PANORAMIC", "PLANAR_OR_PANORAMIC", "WATERMARK", "MULTIPLE"};
  return config >= 0 && config <= 8 ? names[config] : "INVALID";
}

TwoViewGeometry TwoViewGeometry::Inverted() const {
  TwoViewGeometry g = *this;
  g.F = F.transpose();
  g.E = E.transpose();
  if (H.determinant() != 0.0) g.H = H.inverse();
  const Eigen::Quaterniond q(qvec[0], qvec[1], qvec[2], qvec[3]);
  const Eigen::Quaterniond qi = q.conjugate();
  g.qvec = Eigen::Vector4d(qi.w(), qi.x(), qi.y(), qi.z());
  g.tvec = -(qi.normalized().toRotationMatrix() * tvec);
  for (auto& m : g.inlier_matches) std::swap(m[0], m[1]);
  return g;
}

void RequireDatabase(const std::string& path) {
  std::error_code ec;
  if (path.empty()) RGM_USER_ERROR << "no --database_path given";
  if (std::filesystem::is_directory(path, ec)) RGM_USER_ERROR << path << ": is a folder, not a database file";
  if (!std::filesystem::exists(path, ec)) {
    RGM_USER_ERROR << path << ": database does not exist (make it with rgm database_creator or rgm reconstruct)";
  }
}

int64_t ImagePairToPairId(int64_t image_id1, int64_t image_id2) {
  if (image_id1 > image_id2) std::swap(image_id1, image_id2);
  return kMaxNumImages * image_id1 + image_id2;
}

std::pair<int64_t, int64_t> PairIdToImagePair(int64_t pair_id) {
  const int64_t image_id2 = pair_id % kMaxNumImages;
  return {(pair_id - image_id2) / kMaxNumImages, image_id2};
}

Database::Database(const std::string& path) : path_(path) {
  const auto parent = std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty() && !std::filesystem::is_directory(parent, ec)) {
    RGM_USER_ERROR << path << ": the folder of the database does not exist";
  }
  if (std::filesystem::is_directory(path, ec)) RGM_USER_ERROR << path << ": is a folder, not a database file";
  if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) != SQLITE_OK) {
    const std::string message = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    RGM_USER_ERROR << path << ": cannot open database: " << message;
  }
  sqlite3_busy_timeout(db_, 10000);
  if (sqlite3_db_readonly(db_, "main") == 1) {
    sqlite3_close(db_);
    db_ = nullptr;
    RGM_USER_ERROR << path << ": cannot write the database (a read-only file, folder or file system); rgm writes "
                   << "cameras, images, keypoints, matches and geometries into it";
  }
  // A file that is not SQLite fails on its first read.
  char* error = nullptr;
  if (sqlite3_exec(db_, "PRAGMA quick_check;", nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string message = error ? error : "unknown error";
    sqlite3_free(error);
    sqlite3_close(db_);
    db_ = nullptr;
    if (message.find("readonly") != std::string::npos || message.find("unable to open") != std::string::npos) {
      RGM_USER_ERROR << path << ": cannot open the database for writing (" << message
                     << "; is its folder read-only?)";
    }
    RGM_USER_ERROR << path << ": not a valid COLMAP database (" << message << ")";
  }
  Execute("PRAGMA foreign_keys = ON;");
  CreateTables();
}

Database::~Database() {
  if (db_) sqlite3_close(db_);
}

void Database::Execute(const std::string& sql) {
  char* error = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string message = error ? error : "unknown error";
    sqlite3_free(error);
    RGM_USER_ERROR << path_ << ": database error: " << message << " (in: " << sql.substr(0, 80) << ")";
  }
}

void Database::CreateTables() {
  DatabaseTransaction transaction(this);
  for (const std::string& sql : Colmap38Schema()) Execute(sql);
  Execute("PRAGMA user_version = 3800;");
  transaction.Commit();
}

sqlite3_stmt* Database::Prepare(const std::string& sql) const {
  sqlite3_stmt* stmt = nullptr;
  if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &stmt, nullptr) != SQLITE_OK) {
    RGM_USER_ERROR << path_ << ": database error: " << sqlite3_errmsg(db_) << " (in: " << sql << ")";
  }
  return stmt;
}

namespace {
void Step(sqlite3* db, sqlite3_stmt* stmt, const std::string& path) {
  const int rc = sqlite3_step(stmt);
  if (rc != SQLITE_DONE && rc != SQLITE_ROW) RGM_USER_ERROR << path << ": database write failed: " << sqlite3_errmsg(db);
}
}  // namespace

sqlite3_stmt* Database::PreparePair(const std::string& sql, int64_t image_id1, int64_t image_id2) const {
  sqlite3_stmt* s = Prepare(sql);
  sqlite3_bind_int64(s, 1, ImagePairToPairId(image_id1, image_id2));
  return s;
}

int64_t Database::CountRows(const std::string& sql) const {
  Statement s(Prepare(sql));
  return sqlite3_step(s) == SQLITE_ROW ? sqlite3_column_int64(s, 0) : 0;
}

// ---- cameras ----

namespace {

// model, width, height, params, prior_focal_length: the parameters first .. first + 4.
void BindCameraFields(sqlite3_stmt* s, int first, const Camera& camera) {
  sqlite3_bind_int64(s, first, camera.model_id);
  sqlite3_bind_int64(s, first + 1, camera.width);
  sqlite3_bind_int64(s, first + 2, camera.height);
  sqlite3_bind_blob(s, first + 3, camera.params.data(), static_cast<int>(camera.params.size() * sizeof(double)),
                    SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, first + 4, camera.prior_focal_length ? 1 : 0);
}

}  // namespace

int64_t Database::WriteCamera(const Camera& camera) {
  CameraModelById(camera.model_id);
  Statement s(Prepare("INSERT INTO cameras(camera_id, model, width, height, params, prior_focal_length) "
                      "VALUES(?, ?, ?, ?, ?, ?);"));
  if (camera.camera_id > 0) sqlite3_bind_int64(s, 1, camera.camera_id);
  else sqlite3_bind_null(s, 1);
  BindCameraFields(s, 2, camera);
  Step(db_, s, path_);
  return sqlite3_last_insert_rowid(db_);
}

void Database::UpdateCamera(const Camera& camera) {
  Statement s(Prepare("UPDATE cameras SET model=?, width=?, height=?, params=?, prior_focal_length=? WHERE camera_id=?;"));
  BindCameraFields(s, 1, camera);
  sqlite3_bind_int64(s, 6, camera.camera_id);
  Step(db_, s, path_);
}

namespace {
Camera CameraFromRow(sqlite3_stmt* s) {
  Camera c;
  c.camera_id = sqlite3_column_int64(s, 0);
  c.model_id = static_cast<int>(sqlite3_column_int64(s, 1));
  c.width = sqlite3_column_int64(s, 2);
  c.height = sqlite3_column_int64(s, 3);
  c.params = BlobToVector<double>(s, 4);
  c.prior_focal_length = sqlite3_column_int64(s, 5) != 0;
  return c;
}
}  // namespace

Camera Database::ReadCamera(int64_t camera_id) const {
  Statement s(Prepare("SELECT camera_id, model, width, height, params, prior_focal_length FROM cameras WHERE camera_id=?;"));
  sqlite3_bind_int64(s, 1, camera_id);
  if (sqlite3_step(s) != SQLITE_ROW) RGM_USER_ERROR << path_ << ": no camera with id " << camera_id;
  return CameraFromRow(s);
}

std::vector<Camera> Database::ReadAllCameras() const {
  Statement s(Prepare("SELECT camera_id, model, width, height, params, prior_focal_length FROM cameras ORDER BY camera_id;"));
  std::vector<Camera> cameras;
  while (sqlite3_step(s) == SQLITE_ROW) cameras.push_back(CameraFromRow(s));
  return cameras;
}

int64_t Database::NumCameras() const { return CountRows("SELECT COUNT(*) FROM cameras;"); }

// ---- images ----

int64_t Database::WriteImage(const Image& image) {
  Statement s(Prepare("INSERT INTO images(image_id, name, camera_id, prior_qw, prior_qx, prior_qy, prior_qz, "
                      "prior_tx, prior_ty, prior_tz) VALUES(?, ?, ?, NULL, NULL, NULL, NULL, NULL, NULL, NULL);"));
  if (image.image_id > 0) sqlite3_bind_int64(s, 1, image.image_id);
  else sqlite3_bind_null(s, 1);
  sqlite3_bind_text(s, 2, image.name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 3, image.camera_id);
  Step(db_, s, path_);
  return sqlite3_last_insert_rowid(db_);
}

bool Database::ExistsImageWithName(const std::string& name) const { return ReadImageWithName(name).has_value(); }

std::optional<Image> Database::ReadImageWithName(const std::string& name) const {
  Statement s(Prepare("SELECT image_id, name, camera_id FROM images WHERE name=?;"));
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  if (sqlite3_step(s) != SQLITE_ROW) return std::nullopt;
  return Image{sqlite3_column_int64(s, 0), reinterpret_cast<const char*>(sqlite3_column_text(s, 1)),
               sqlite3_column_int64(s, 2)};
}

std::vector<Image> Database::ReadAllImages() const {
  Statement s(Prepare("SELECT image_id, name, camera_id FROM images ORDER BY image_id;"));
  std::vector<Image> images;
  while (sqlite3_step(s) == SQLITE_ROW) {
    images.push_back({sqlite3_column_int64(s, 0), reinterpret_cast<const char*>(sqlite3_column_text(s, 1)),
                      sqlite3_column_int64(s, 2)});
  }
  return images;
}

int64_t Database::NumImages() const { return CountRows("SELECT COUNT(*) FROM images;"); }

// ---- keypoints ----

void Database::WriteKeypoints(int64_t image_id, const Keypoints& keypoints) {
  Statement s(Prepare("INSERT OR REPLACE INTO keypoints(image_id, rows, cols, data) VALUES(?, ?, 2, ?);"));
  sqlite3_bind_int64(s, 1, image_id);
  sqlite3_bind_int64(s, 2, static_cast<int64_t>(keypoints.size()));
  sqlite3_bind_blob(s, 3, keypoints.data(), static_cast<int>(keypoints.size() * sizeof(float) * 2), SQLITE_TRANSIENT);
  Step(db_, s, path_);
}

bool Database::ExistsKeypoints(int64_t image_id) const {
  return CountRows("SELECT COUNT(*) FROM keypoints WHERE image_id=" + std::to_string(image_id) + ";") > 0;
}

Keypoints Database::ReadKeypoints(int64_t image_id) const {
  Statement s(Prepare("SELECT rows, cols, data FROM keypoints WHERE image_id=?;"));
  sqlite3_bind_int64(s, 1, image_id);
  Keypoints keypoints;
  if (sqlite3_step(s) != SQLITE_ROW) return keypoints;
  const int64_t rows = sqlite3_column_int64(s, 0), cols = sqlite3_column_int64(s, 1);
  const auto data = BlobToVector<float>(s, 2);
  if (cols < 2 || static_cast<int64_t>(data.size()) != rows * cols) {
    RGM_USER_ERROR << path_ << ": keypoints of image " << image_id << " are corrupt";
  }
  keypoints.resize(rows);
  for (int64_t i = 0; i < rows; ++i) keypoints[i] = {data[i * cols], data[i * cols + 1]};
  return keypoints;
}

int64_t Database::NumKeypointRows() const { return CountRows("SELECT COUNT(*) FROM keypoints;"); }

std::map<int64_t, int64_t> Database::ReadKeypointCounts() const {
  Statement s(Prepare("SELECT image_id, rows FROM keypoints;"));
  std::map<int64_t, int64_t> counts;
  while (sqlite3_step(s) == SQLITE_ROW) counts[sqlite3_column_int64(s, 0)] = sqlite3_column_int64(s, 1);
  return counts;
}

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
  if (!g.inlier_matches.empty()) {
    const auto F = RowMajor(g.F), E = RowMajor(g.E), H = RowMajor(g.H);
    sqlite3_bind_blob(s, 5, F.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 6, E.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 7, H.data(), 9 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 8, g.qvec.data(), 4 * sizeof(double), SQLITE_TRANSIENT);
    sqlite3_bind_blob(s, 9, g.tvec.data(), 3 * sizeof(double), SQLITE_TRANSIENT);
  } else {
    // As COLMAP: empty blobs when there are no inliers.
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

// ---- transactions ----

DatabaseTransaction::DatabaseTransaction(Database* database) : database_(database) {
  database_->Execute("BEGIN TRANSACTION;");
}

DatabaseTransaction::~DatabaseTransaction() {
  if (!done_) sqlite3_exec(database_->db_, "ROLLBACK;", nullptr, nullptr, nullptr);
}

void DatabaseTransaction::Commit() {
  database_->Execute("COMMIT;");
  done_ = true;
}

}  // namespace rgm
