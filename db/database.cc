#include "db/database.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cstring>
#include <filesystem>
#include <limits>

#include "db/sqlite_rows.h"
#include "util/logging.h"

namespace rgm {

using db_internal::Statement;
using db_internal::BlobToVector;
using db_internal::Step;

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

Database::Database(const std::string& path, SchemaVersion create) : path_(path) {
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
  SchemaVersion found;
  bool exists = false;
  try {
    exists = DetectSchema(db_, path_, &found);  // an unknown or newer schema: refused here
  } catch (...) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
  // Another process writing (a colmap command, the COLMAP GUI, a second rgm):
  // refused before anything is written rather than failing half-way.
  sqlite3_busy_timeout(db_, 2000);  // a short transaction of another writer may end meanwhile
  const int probe = sqlite3_exec(db_, "BEGIN IMMEDIATE; ROLLBACK;", nullptr, nullptr, nullptr);
  sqlite3_busy_timeout(db_, 10000);
  if (probe != SQLITE_OK) {
    const std::string message = sqlite3_errmsg(db_);
    sqlite3_exec(db_, "ROLLBACK;", nullptr, nullptr, nullptr);
    sqlite3_close(db_);
    db_ = nullptr;
    RGM_USER_ERROR << path << ": another process holds the database's write lock (" << message
                   << "); nothing was written. Run again when it is done";
  }
  if (!exists) CreateTables(create);
  schema_ = exists ? found : create;
  schema_cookie_ = static_cast<int>(CountRows("PRAGMA schema_version;"));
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

void Database::CopyTo(const std::string& path) {
  std::error_code ec;
  std::filesystem::remove(path, ec);
  Statement s(Prepare("VACUUM INTO ?;"));
  sqlite3_bind_text(s, 1, path.c_str(), -1, SQLITE_TRANSIENT);
  if (sqlite3_step(s) != SQLITE_DONE) RGM_USER_ERROR << path_ << ": cannot copy it to " << path << ": " << sqlite3_errmsg(db_);
}

void Database::CreateTables(SchemaVersion version) {
  const DatabaseSchema& schema = SchemaFor(version);
  DatabaseTransaction transaction(this);
  for (const std::string& sql : schema.statements) Execute(sql);
  Execute("PRAGMA user_version = " + std::to_string(schema.user_version) + ";");
  transaction.Commit();
}

const DatabaseSchema& Database::schema() const {
  const int cookie = static_cast<int>(CountRows("PRAGMA schema_version;"));
  if (cookie != schema_cookie_) {
    SchemaVersion version;
    if (DetectSchema(db_, path_, &version)) schema_ = version;
    schema_cookie_ = cookie;
  }
  return SchemaFor(schema_);
}

sqlite3_stmt* Database::Prepare(const std::string& sql) const {
  sqlite3_stmt* stmt = nullptr;
  if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &stmt, nullptr) != SQLITE_OK) {
    RGM_USER_ERROR << path_ << ": database error: " << sqlite3_errmsg(db_) << " (in: " << sql << ")";
  }
  return stmt;
}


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
  // A database whose images have no frames (one from before 3.12 that a newer
  // COLMAP migrated) stays without: COLMAP then makes one per image itself,
  // but once one image has a frame it requires one of every image.
  const bool frames = schema().frames && (CountRows("SELECT EXISTS(SELECT 1 FROM frames);") > 0 ||
                                          CountRows("SELECT EXISTS(SELECT 1 FROM images);") == 0);
  // The prior_* columns of 3.8 default to NULL, as COLMAP writes them.
  Statement s(Prepare("INSERT INTO images(image_id, name, camera_id) VALUES(?, ?, ?);"));
  if (image.image_id > 0) sqlite3_bind_int64(s, 1, image.image_id);
  else sqlite3_bind_null(s, 1);
  sqlite3_bind_text(s, 2, image.name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 3, image.camera_id);
  Step(db_, s, path_);
  const int64_t image_id = sqlite3_last_insert_rowid(db_);
  if (frames) WriteFrameOfImage(image_id, image.camera_id);
  return image_id;
}

void Database::WriteGpsPrior(int64_t image_id, int64_t camera_id, const Eigen::Vector3d& position) {
  const DatabaseSchema& schema = this->schema();
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  const std::vector<double> covariance(9, kNaN), gravity(3, kNaN);
  constexpr int kWgs84 = 0;  // COLMAP's PosePrior::CoordinateSystem::WGS84
  const auto bind_blob = [](sqlite3_stmt* s, int column, const double* data, int count) {
    sqlite3_bind_blob(s, column, data, count * static_cast<int>(sizeof(double)), SQLITE_TRANSIENT);
  };
  if (schema.image_priors) {
    Statement s(Prepare("UPDATE images SET prior_tx=?, prior_ty=?, prior_tz=? WHERE image_id=?;"));
    for (int k = 0; k < 3; ++k) sqlite3_bind_double(s, k + 1, position[k]);
    sqlite3_bind_int64(s, 4, image_id);
    Step(db_, s, path_);
  } else if (schema.priors_per_datum) {
    Statement s(Prepare("INSERT OR REPLACE INTO pose_priors(pose_prior_id, corr_data_id, corr_sensor_id, "
                        "corr_sensor_type, position, position_covariance, gravity, coordinate_system) "
                        "VALUES(NULL, ?, ?, 0, ?, ?, ?, ?);"));
    sqlite3_bind_int64(s, 1, image_id);
    sqlite3_bind_int64(s, 2, camera_id);
    bind_blob(s, 3, position.data(), 3);
    bind_blob(s, 4, covariance.data(), 9);
    bind_blob(s, 5, gravity.data(), 3);
    sqlite3_bind_int(s, 6, kWgs84);
    Step(db_, s, path_);
  } else {
    // 3.10: position and coordinate system; 3.11-3.13 also the covariance.
    const bool covariance_column = schema.version != SchemaVersion::k310;
    Statement s(Prepare(std::string("INSERT OR REPLACE INTO pose_priors(image_id, position, coordinate_system") +
                        (covariance_column ? ", position_covariance) VALUES(?, ?, ?, ?);" : ") VALUES(?, ?, ?);")));
    sqlite3_bind_int64(s, 1, image_id);
    bind_blob(s, 2, position.data(), 3);
    sqlite3_bind_int(s, 3, kWgs84);
    if (covariance_column) bind_blob(s, 4, covariance.data(), 9);
    Step(db_, s, path_);
  }
}

void Database::WriteFrameOfImage(int64_t image_id, int64_t camera_id) {
  constexpr int kCameraSensor = 0;  // COLMAP's SensorType::CAMERA
  int64_t rig_id = -1;
  {
    Statement s(Prepare("SELECT rig_id FROM rigs WHERE ref_sensor_id=? AND ref_sensor_type=? UNION "
                        "SELECT rig_id FROM rig_sensors WHERE sensor_id=? AND sensor_type=?;"));
    for (int i : {1, 3}) {
      sqlite3_bind_int64(s, i, camera_id);
      sqlite3_bind_int(s, i + 1, kCameraSensor);
    }
    if (sqlite3_step(s) == SQLITE_ROW) rig_id = sqlite3_column_int64(s, 0);
  }
  if (rig_id < 0) {
    Statement s(Prepare("INSERT INTO rigs(rig_id, ref_sensor_id, ref_sensor_type) VALUES(NULL, ?, ?);"));
    sqlite3_bind_int64(s, 1, camera_id);
    sqlite3_bind_int(s, 2, kCameraSensor);
    Step(db_, s, path_);
    rig_id = sqlite3_last_insert_rowid(db_);
  }
  {
    Statement s(Prepare("INSERT INTO frames(frame_id, rig_id) VALUES(NULL, ?);"));
    sqlite3_bind_int64(s, 1, rig_id);
    Step(db_, s, path_);
  }
  const int64_t frame_id = sqlite3_last_insert_rowid(db_);
  Statement s(Prepare("INSERT INTO frame_data(frame_id, data_id, sensor_id, sensor_type) VALUES(?, ?, ?, ?);"));
  sqlite3_bind_int64(s, 1, frame_id);
  sqlite3_bind_int64(s, 2, image_id);
  sqlite3_bind_int64(s, 3, camera_id);
  sqlite3_bind_int(s, 4, kCameraSensor);
  Step(db_, s, path_);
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

int64_t Database::NumFrames() const { return schema().frames ? CountRows("SELECT COUNT(*) FROM frames;") : 0; }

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
