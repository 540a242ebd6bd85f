// The COLMAP database, written with SQLite following COLMAP's schema of the
// version at hand exactly (db/schema.h: 3.8 to 4.2, the same tables,
// columns, indexes and user_version), so that COLMAP reads what we write as
// its own and we read what COLMAP writes. An existing database keeps its
// schema: rgm writes each version's rows as that version expects.
//
// Conventions (as COLMAP):
//  - keypoints: float32 rows (x, y[, ...]) with the first pixel's centre at
//    (0.5, 0.5);
//  - matches: uint32 (idx1, idx2) rows under pair_id = 2147483647 * min + max,
//    the columns swapped when image_id1 > image_id2;
//  - two-view geometries: config as TwoViewGeometry::ConfigurationType, F, E,
//    H as row-major float64 3x3, qvec (w, x, y, z), tvec; when the ids are
//    swapped the geometry is inverted (F^T, E^T, H^-1, inverse pose); in
//    4.x schemas an unset pose (identity) and unset matrices (zero) are NULL;
//  - 3.12+ schemas with frames: each image added gets a frame of the rig
//    whose reference sensor is its camera (made with the first image of the
//    camera), as COLMAP's feature_extractor writes them.
// Every public write is one statement; group them with DatabaseTransaction.
#pragma once

#include <sqlite3.h>

#include <Eigen/Core>
#include <array>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "db/camera_models.h"
#include "db/schema.h"

namespace rgm {

constexpr int64_t kMaxNumImages = 2147483647;

struct Image {
  int64_t image_id = -1;
  std::string name;
  int64_t camera_id = -1;
};

using Keypoints = std::vector<std::array<float, 2>>;
using FeatureMatches = std::vector<std::array<uint32_t, 2>>;

// COLMAP's TwoViewGeometry::ConfigurationType.
enum TwoViewConfig : int {
  kUndefined = 0,
  kDegenerate = 1,
  kCalibrated = 2,
  kUncalibrated = 3,
  kPlanar = 4,
  kPanoramic = 5,
  kPlanarOrPanoramic = 6,
  kWatermark = 7,
  kMultiple = 8,
};
const char* TwoViewConfigName(int config);

struct TwoViewGeometry {
  int config = kUndefined;
  Eigen::Matrix3d F = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d E = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  Eigen::Vector4d qvec = Eigen::Vector4d(1, 0, 0, 0);  // cam2_from_cam1 rotation (w, x, y, z)
  Eigen::Vector3d tvec = Eigen::Vector3d::Zero();      // cam2_from_cam1 translation
  FeatureMatches inlier_matches;

  // The geometry seen from image 2 to image 1.
  TwoViewGeometry Inverted() const;
};

// For commands that read a database an earlier step made: a UserError
// naming `path` when it does not exist or is not a file (Database's
// constructor would create an empty one).
void RequireDatabase(const std::string& path);

int64_t ImagePairToPairId(int64_t image_id1, int64_t image_id2);
std::pair<int64_t, int64_t> PairIdToImagePair(int64_t pair_id);

class Database {
 public:
  // Opens or creates the database file; a new (empty) one gets the tables of
  // `create`. Throws UserError naming the file, before anything is written,
  // when it is not an SQLite database, is corrupt, cannot be created, is of a
  // schema rgm does not know (or a newer COLMAP's), or another process holds
  // its write lock.
  explicit Database(const std::string& path, SchemaVersion create = SchemaVersion::k38);
  ~Database();
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  const std::string& path() const { return path_; }
  // The schema as it is now (a COLMAP that opened the file since may have
  // migrated it: re-read when SQLite's schema_version changed).
  const DatabaseSchema& schema() const;

  // Cameras.
  int64_t WriteCamera(const Camera& camera);  // returns the new camera_id
  void UpdateCamera(const Camera& camera);
  Camera ReadCamera(int64_t camera_id) const;
  std::vector<Camera> ReadAllCameras() const;
  int64_t NumCameras() const;

  // Images.
  int64_t WriteImage(const Image& image);  // returns the new image_id
  bool ExistsImageWithName(const std::string& name) const;
  std::optional<Image> ReadImageWithName(const std::string& name) const;
  std::vector<Image> ReadAllImages() const;
  int64_t NumImages() const;
  int64_t NumFrames() const;  // 0 without frames (schemas before 3.12)
  // An image's GPS position (latitude, longitude, altitude: WGS84) as each
  // version keeps it: 3.8 in images.prior_tx, _ty, _tz; 3.10-3.13 a
  // pose_priors row per image; 4.x one per sensor datum (the image of its
  // camera), covariance and gravity unknown (NaN), as feature_extractor.
  void WriteGpsPrior(int64_t image_id, int64_t camera_id, const Eigen::Vector3d& position);

  // Keypoints.
  void WriteKeypoints(int64_t image_id, const Keypoints& keypoints);
  bool ExistsKeypoints(int64_t image_id) const;
  Keypoints ReadKeypoints(int64_t image_id) const;
  int64_t NumKeypointRows() const;  // images with keypoints
  std::map<int64_t, int64_t> ReadKeypointCounts() const;  // image_id -> keypoints

  // Matches.
  void WriteMatches(int64_t image_id1, int64_t image_id2, const FeatureMatches& matches);
  bool ExistsMatches(int64_t image_id1, int64_t image_id2) const;
  FeatureMatches ReadMatches(int64_t image_id1, int64_t image_id2) const;
  std::vector<std::pair<int64_t, int64_t>> ReadMatchedPairs() const;  // (id1 < id2)
  int64_t NumMatchedPairs() const;
  void ClearMatches();

  // Two-view geometries.
  void WriteTwoViewGeometry(int64_t image_id1, int64_t image_id2, const TwoViewGeometry& geometry);
  bool ExistsTwoViewGeometry(int64_t image_id1, int64_t image_id2) const;
  TwoViewGeometry ReadTwoViewGeometry(int64_t image_id1, int64_t image_id2) const;
  std::vector<std::pair<int64_t, int64_t>> ReadTwoViewGeometryPairs() const;
  int64_t NumVerifiedPairs() const;  // rows with inliers
  // (id1 < id2) -> rows of `matches` or of `two_view_geometries` (inliers), pairs with rows > 0.
  std::map<std::pair<int64_t, int64_t>, int64_t> ReadMatchCounts() const;
  std::map<std::pair<int64_t, int64_t>, int64_t> ReadInlierCounts() const;
  void ClearTwoViewGeometries();

  // A consistent copy of the whole database at `path` (SQLite's VACUUM
  // INTO: committed rows, the write-ahead log's included).
  void CopyTo(const std::string& path);

  // Raw SQL for transactions and tests.
  void Execute(const std::string& sql);

 private:
  friend class DatabaseTransaction;
  void CreateTables(SchemaVersion version);
  // A frame (and, for a camera's first image, its rig) for an image just added.
  void WriteFrameOfImage(int64_t image_id, int64_t camera_id);
  sqlite3_stmt* Prepare(const std::string& sql) const;
  // Prepare, with the pair's pair_id bound to the first parameter.
  sqlite3_stmt* PreparePair(const std::string& sql, int64_t image_id1, int64_t image_id2) const;
  int64_t CountRows(const std::string& sql) const;
  // Whether `table` (matches, two_view_geometries) has the pair's row.
  bool ExistsPairRow(const char* table, int64_t image_id1, int64_t image_id2) const;
  // The image pairs of a query's pair_id column.
  std::vector<std::pair<int64_t, int64_t>> ReadPairs(const char* sql) const;
  // (pair, count) of a query's (pair_id, count) columns.
  std::map<std::pair<int64_t, int64_t>, int64_t> ReadPairCounts(const char* sql) const;

  std::string path_;
  sqlite3* db_ = nullptr;
  mutable SchemaVersion schema_ = SchemaVersion::k38;
  mutable int schema_cookie_ = -1;  // PRAGMA schema_version when schema_ was read
};

// BEGIN ... COMMIT. Without Commit(), the destructor rolls back, so a failure
// half-way through leaves the database as it was.
class DatabaseTransaction {
 public:
  explicit DatabaseTransaction(Database* database);
  ~DatabaseTransaction();
  void Commit();

 private:
  Database* database_;
  bool done_ = false;
};

}  // namespace rgm
