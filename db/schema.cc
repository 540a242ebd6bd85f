#include "db/schema.h"

#include <map>
#include <set>
#include <sstream>

#include "util/logging.h"

namespace rgm {
namespace {

// COLMAP's CREATE statements, named by table (or index) and the first
// version that writes each text.
constexpr const char* kCameras38 =
    "CREATE TABLE IF NOT EXISTS cameras   (camera_id            INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,"
    "    model                INTEGER                             NOT NULL,"
    "    width                INTEGER                             NOT NULL,"
    "    height               INTEGER                             NOT NULL,    params               BLOB,"
    "    prior_focal_length   INTEGER                             NOT NULL);";
constexpr const char* kImages38 =
    "CREATE TABLE IF NOT EXISTS images   (image_id   INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,"
    "    name       TEXT                                NOT NULL UNIQUE,"
    "    camera_id  INTEGER                             NOT NULL,    prior_qw   REAL,    prior_qx   REAL,"
    "    prior_qy   REAL,    prior_qz   REAL,    prior_tx   REAL,    prior_ty   REAL,    prior_tz   REAL,"
    "CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),"
    "FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));";
constexpr const char* kIndexName38 =
    "CREATE UNIQUE INDEX IF NOT EXISTS index_name ON images(name);";
constexpr const char* kKeypoints38 =
    "CREATE TABLE IF NOT EXISTS keypoints   (image_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,"
    "    data      BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kDescriptors38 =
    "CREATE TABLE IF NOT EXISTS descriptors   (image_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,"
    "    data      BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kMatches38 =
    "CREATE TABLE IF NOT EXISTS matches   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,"
    "    data     BLOB);";
constexpr const char* kTwoViewGeometries38 =
    "CREATE TABLE IF NOT EXISTS two_view_geometries   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,"
    "    data     BLOB,    config   INTEGER               NOT NULL,    F        BLOB,    E        BLOB,"
    "    H        BLOB,    qvec     BLOB,    tvec     BLOB);";
constexpr const char* kImages310 =
    "CREATE TABLE IF NOT EXISTS images   (image_id   INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,"
    "    name       TEXT                                NOT NULL UNIQUE,"
    "    camera_id  INTEGER                             NOT NULL,"
    "CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),"
    "FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));";
constexpr const char* kPosePriors310 =
    "CREATE TABLE IF NOT EXISTS pose_priors   (image_id          INTEGER  PRIMARY KEY  NOT NULL,"
    "    position          BLOB,    coordinate_system INTEGER               NOT NULL,"
    "FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kPosePriors311 =
    "CREATE TABLE IF NOT EXISTS pose_priors   (image_id                   INTEGER  PRIMARY KEY  NOT NULL,"
    "    position                   BLOB,    coordinate_system          INTEGER               NOT NULL,"
    "    position_covariance        BLOB,"
    "FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kRigs312 =
    "CREATE TABLE IF NOT EXISTS rigs   (rig_id               INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,"
    "    ref_sensor_id        INTEGER                             NOT NULL,"
    "    ref_sensor_type      INTEGER                             NOT NULL);";
constexpr const char* kRigRefSensorAssignment312 =
    "CREATE UNIQUE INDEX IF NOT EXISTS rig_ref_sensor_assignment ON    rigs(ref_sensor_id, ref_sensor_type);";
constexpr const char* kRigSensors312 =
    "CREATE TABLE IF NOT EXISTS rig_sensors   (rig_id               INTEGER                             NOT NULL,"
    "    sensor_id            INTEGER                             NOT NULL,"
    "    sensor_type          INTEGER                             NOT NULL,    sensor_from_rig      BLOB,"
    "FOREIGN KEY(rig_id) REFERENCES rigs(rig_id) ON DELETE CASCADE);";
constexpr const char* kRigSensorAssignment312 =
    "CREATE UNIQUE INDEX IF NOT EXISTS rig_sensor_assignment ON    rig_sensors(sensor_id, sensor_type);";
constexpr const char* kFrames312 =
    "CREATE TABLE IF NOT EXISTS frames   (frame_id             INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,"
    "    rig_id               INTEGER                             NOT NULL,"
    "    FOREIGN KEY(rig_id) REFERENCES rigs(rig_id) ON DELETE CASCADE);";
constexpr const char* kFrameData312 =
    "CREATE TABLE IF NOT EXISTS frame_data   (frame_id             INTEGER                             NOT NULL,"
    "    data_id              INTEGER                             NOT NULL,"
    "    sensor_id            INTEGER                             NOT NULL,"
    "    sensor_type          INTEGER                             NOT NULL,"
    "    FOREIGN KEY(frame_id) REFERENCES frames(frame_id) ON DELETE CASCADE);";
constexpr const char* kFrameSensorAssignment312 =
    "CREATE UNIQUE INDEX IF NOT EXISTS frame_sensor_assignment ON    frame_data(data_id, sensor_type);";
constexpr const char* kImages312 =
    "CREATE TABLE IF NOT EXISTS images   (image_id   INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,"
    "    name       TEXT                                NOT NULL UNIQUE,"
    "    camera_id  INTEGER                             NOT NULL,"
    "    CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),"
    "    FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));";
constexpr const char* kPosePriors312 =
    "CREATE TABLE IF NOT EXISTS pose_priors   (image_id                   INTEGER  PRIMARY KEY  NOT NULL,"
    "    position                   BLOB,    coordinate_system          INTEGER               NOT NULL,"
    "    position_covariance        BLOB,"
    "    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kKeypoints312 =
    "CREATE TABLE IF NOT EXISTS keypoints   (image_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,"
    "    data      BLOB,    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kDescriptors312 =
    "CREATE TABLE IF NOT EXISTS descriptors   (image_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,"
    "    data      BLOB,    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kPosePriors40 =
    "CREATE TABLE IF NOT EXISTS pose_priors   (pose_prior_id              INTEGER  PRIMARY KEY  NOT NULL,"
    "    corr_data_id               INTEGER               NOT NULL,"
    "    corr_sensor_id             INTEGER               NOT NULL,"
    "    corr_sensor_type           INTEGER               NOT NULL,    position                   BLOB,"
    "    position_covariance        BLOB,    gravity                    BLOB,"
    "    coordinate_system          INTEGER               NOT NULL);";
constexpr const char* kPosePriorDataAssignment40 =
    "CREATE UNIQUE INDEX IF NOT EXISTS pose_prior_data_assignment ON    pose_priors(corr_data_id, corr_sensor_id, corr_sensor_type);";
constexpr const char* kDescriptors40 =
    "CREATE TABLE IF NOT EXISTS descriptors   (image_id      INTEGER  PRIMARY KEY  NOT NULL,"
    "    type          INTEGER               NOT NULL,    rows          INTEGER               NOT NULL,"
    "    cols          INTEGER               NOT NULL,    data          BLOB,"
    "    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);";
constexpr const char* kTwoViewGeometries42 =
    "CREATE TABLE IF NOT EXISTS two_view_geometries   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,"
    "    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,"
    "    data     BLOB,    config   INTEGER               NOT NULL,    F        BLOB,    E        BLOB,"
    "    H        BLOB,    qvec     BLOB,    tvec     BLOB,    camera1  BLOB,    camera2  BLOB);";

std::vector<std::string> Statements(std::initializer_list<const char*> list) {
  return std::vector<std::string>(list.begin(), list.end());
}

std::map<SchemaVersion, DatabaseSchema> MakeSchemas() {
  const auto frames_first = [](std::initializer_list<const char*> rest) {
    std::vector<std::string> s = Statements({kRigs312, kRigRefSensorAssignment312, kRigSensors312,
                                             kRigSensorAssignment312, kCameras38, kFrames312, kFrameData312,
                                             kFrameSensorAssignment312, kImages312, kIndexName38});
    s.insert(s.end(), rest.begin(), rest.end());
    return s;
  };
  std::map<SchemaVersion, DatabaseSchema> m;
  m[SchemaVersion::k38] = {SchemaVersion::k38, "3.8", 3800, true, false, false, false, false,
                           Statements({kCameras38, kImages38, kIndexName38, kKeypoints38, kDescriptors38, kMatches38,
                                       kTwoViewGeometries38})};
  m[SchemaVersion::k310] = {SchemaVersion::k310, "3.10", 3900, false, false, false, false, false,
                            Statements({kCameras38, kImages310, kIndexName38, kPosePriors310, kKeypoints38,
                                        kDescriptors38, kMatches38, kTwoViewGeometries38})};
  m[SchemaVersion::k311] = {SchemaVersion::k311, "3.11", 3900, false, false, false, false, false,
                            Statements({kCameras38, kImages310, kIndexName38, kPosePriors311, kKeypoints38,
                                        kDescriptors38, kMatches38, kTwoViewGeometries38})};
  m[SchemaVersion::k312] = {SchemaVersion::k312, "3.12", 3900, false, true, false, false, false,
                            frames_first({kPosePriors312, kKeypoints312, kDescriptors312, kMatches38,
                                          kTwoViewGeometries38})};
  m[SchemaVersion::k40] = {SchemaVersion::k40, "4.0", DatabaseVersionNumber(4, 0, 0), false, true, true, true, false,
                           frames_first({kPosePriors40, kPosePriorDataAssignment40, kKeypoints312, kDescriptors40,
                                         kMatches38, kTwoViewGeometries38})};
  m[SchemaVersion::k42] = {SchemaVersion::k42, "4.2", DatabaseVersionNumber(4, 2, 1), false, true, true, true, true,
                           frames_first({kPosePriors40, kPosePriorDataAssignment40, kKeypoints312, kDescriptors40,
                                         kMatches38, kTwoViewGeometries42})};
  return m;
}

// Table -> its column names, from SQLite's own view.
std::map<std::string, std::set<std::string>> Layout(sqlite3* db) {
  std::map<std::string, std::set<std::string>> layout;
  std::vector<std::string> tables;
  sqlite3_stmt* s = nullptr;
  if (sqlite3_prepare_v2(db, "SELECT name FROM sqlite_master WHERE type='table';", -1, &s, nullptr) == SQLITE_OK) {
    while (sqlite3_step(s) == SQLITE_ROW) tables.emplace_back(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)));
  }
  sqlite3_finalize(s);
  for (const std::string& table : tables) {
    auto& columns = layout[table];
    if (sqlite3_prepare_v2(db, ("PRAGMA table_info(\"" + table + "\");").c_str(), -1, &s, nullptr) != SQLITE_OK) continue;
    while (sqlite3_step(s) == SQLITE_ROW) columns.insert(reinterpret_cast<const char*>(sqlite3_column_text(s, 1)));
    sqlite3_finalize(s);
  }
  return layout;
}

int UserVersion(sqlite3* db) {
  sqlite3_stmt* s = nullptr;
  int version = 0;
  if (sqlite3_prepare_v2(db, "PRAGMA user_version;", -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW) {
    version = sqlite3_column_int(s, 0);
  }
  sqlite3_finalize(s);
  return version;
}

std::string VersionText(int number) {
  std::ostringstream text;
  text << number / 1000000 << "." << number / 10000 % 100 << "." << number / 100 % 100;
  return text.str();
}

}  // namespace

int DatabaseVersionNumber(int major, int minor, int patch) { return major * 1000000 + minor * 10000 + patch * 100; }

int NewestKnownDatabaseVersion() { return DatabaseVersionNumber(4, 2, 99) + 99; }

const DatabaseSchema& SchemaFor(SchemaVersion version) {
  static const std::map<SchemaVersion, DatabaseSchema> schemas = MakeSchemas();
  return schemas.at(version);
}

const std::vector<SchemaVersion>& AllSchemaVersions() {
  static const std::vector<SchemaVersion> all = {SchemaVersion::k38, SchemaVersion::k310, SchemaVersion::k311,
                                                 SchemaVersion::k312, SchemaVersion::k40,  SchemaVersion::k42};
  return all;
}

SchemaVersion SchemaForColmapVersion(const std::string& version) {
  int major = -1, minor = -1;
  char dot = 0;
  std::istringstream in(version);
  if (!(in >> major >> dot >> minor) || dot != '.') {
    RGM_USER_ERROR << "colmap version '" << version << "' is not of the form MAJOR.MINOR";
  }
  const int v = major * 100 + minor;
  if (v < 308) RGM_USER_ERROR << "COLMAP " << version << " is older than 3.8, the oldest schema rgm writes";
  if (v < 310) return SchemaVersion::k38;
  if (v < 311) return SchemaVersion::k310;
  if (v < 312) return SchemaVersion::k311;
  if (v < 400) return SchemaVersion::k312;
  if (v < 402) return SchemaVersion::k40;
  return SchemaVersion::k42;
}

SchemaVersion ParseSchemaName(const std::string& name, const std::string& flag) {
  static const std::map<std::string, SchemaVersion> names = {
      {"3.8", SchemaVersion::k38},   {"3.9", SchemaVersion::k38},   {"3.10", SchemaVersion::k310},
      {"3.11", SchemaVersion::k311}, {"3.12", SchemaVersion::k312}, {"3.13", SchemaVersion::k312},
      {"4.0", SchemaVersion::k40},   {"4.1", SchemaVersion::k40},   {"4.2", SchemaVersion::k42}};
  const auto it = names.find(name);
  if (it == names.end()) {
    RGM_USER_ERROR << "--" << flag << " " << name << ": not a COLMAP schema rgm writes (3.8, 3.10, 3.11, 3.12, 4.0, 4.2)";
  }
  return it->second;
}

bool DetectSchema(sqlite3* db, const std::string& path, SchemaVersion* version) {
  const auto layout = Layout(db);
  if (layout.empty()) return false;
  const int user_version = UserVersion(db);
  if (user_version > NewestKnownDatabaseVersion()) {
    RGM_USER_ERROR << path << ": a database of COLMAP " << VersionText(user_version) << " (user_version "
                   << user_version << "), newer than the newest schema rgm knows (4.2); nothing was written. "
                   << "Use a COLMAP of 4.2 or older, or a newer rgm";
  }
  for (const char* table : {"cameras", "images", "keypoints", "descriptors", "matches", "two_view_geometries"}) {
    if (!layout.count(table)) {
      RGM_USER_ERROR << path << ": not a COLMAP database of a schema rgm knows: it has no table '" << table
                     << "'; nothing was written";
    }
  }
  const auto has = [&](const std::string& table, const std::string& column) {
    const auto it = layout.find(table);
    return it != layout.end() && it->second.count(column) > 0;
  };
  const bool frames = layout.count("rigs") && layout.count("rig_sensors") && layout.count("frames") &&
                      layout.count("frame_data");
  if (has("pose_priors", "pose_prior_id") && frames) {
    *version = has("two_view_geometries", "camera1") ? SchemaVersion::k42 : SchemaVersion::k40;
  } else if (has("pose_priors", "image_id")) {
    *version = frames ? SchemaVersion::k312
                      : has("pose_priors", "position_covariance") ? SchemaVersion::k311 : SchemaVersion::k310;
  } else if (!layout.count("pose_priors") && has("images", "prior_qw") && !frames) {
    *version = SchemaVersion::k38;
  } else {
    RGM_USER_ERROR << path << ": a COLMAP database of a layout rgm does not know (user_version " << user_version
                   << "; pose priors neither in images nor in a pose_priors table of 3.10-4.2); nothing was written";
  }
  return true;
}

}  // namespace rgm
