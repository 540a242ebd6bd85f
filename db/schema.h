// The COLMAP database schemas rgm reads and writes, 3.8 to 4.2, and how to
// tell them apart. COLMAP's own user_version does not: 3.9 to 3.13 all write
// 3900, so a database is recognised by its tables and columns, as COLMAP's
// migrations do (COLMAP's database.cc / database_sqlite.cc at each tag):
//
//   3.8  (3.8-3.9)   pose priors in images.prior_qw .. prior_tz
//   3.10             images without priors; pose_priors(image_id, position, coordinate_system)
//   3.11             pose_priors.position_covariance
//   3.12 (3.12-3.13) rigs, rig_sensors, frames, frame_data; once a frame exists every image needs one
//   4.0  (4.0-4.1)   pose_priors rebuilt per sensor datum (pose_prior_id, corr_*, gravity), descriptors.type;
//                    unset poses and matrices of two_view_geometries written as NULL
//   4.2              two_view_geometries.camera1, camera2
//
// The CREATE statements are COLMAP's own text, in its order (checked against
// the empty databases of the real 3.8, 3.10 and 4.2.1 binaries and against
// COLMAP's source for 3.11, 3.12 and 4.0: tests/db/schemas/*.sql).
#pragma once

#include <sqlite3.h>

#include <string>
#include <vector>

namespace rgm {

enum class SchemaVersion { k38, k310, k311, k312, k40, k42 };

struct DatabaseSchema {
  SchemaVersion version;
  const char* name;  // "3.8", ..., "4.2"
  int user_version;  // what that COLMAP's database_creator writes
  bool image_priors;        // images.prior_* columns
  bool frames;              // rigs, rig_sensors, frames, frame_data
  bool priors_per_datum;    // 4.x pose_priors (pose_prior_id, corr_data_id, ...)
  bool null_unset_geometry; // NULL for unset qvec/tvec and zero F, E, H
  bool two_view_cameras;    // two_view_geometries.camera1, camera2
  std::vector<std::string> statements;  // CREATE TABLE / INDEX, in COLMAP's order
};

const DatabaseSchema& SchemaFor(SchemaVersion version);
const std::vector<SchemaVersion>& AllSchemaVersions();

// COLMAP's database version number: major*1000000 + minor*10000 + patch*100.
int DatabaseVersionNumber(int major, int minor, int patch);
// The newest database version rgm knows (4.2.x); newer ones are refused.
int NewestKnownDatabaseVersion();

// The schema a COLMAP release writes: "3.8", "3.10.0", "4.2.1", ... ->
// the family it belongs to; releases newer than 4.2 get 4.2's (that COLMAP
// migrates it when it opens it). Throws UserError for an unparsable version
// or one before 3.8.
SchemaVersion SchemaForColmapVersion(const std::string& version);
// "3.8", "3.10", "3.11", "3.12", "4.0", "4.2" (also "3.9", "3.13", "4.1") ->
// the schema; UserError naming `flag` otherwise.
SchemaVersion ParseSchemaName(const std::string& name, const std::string& flag);

// The schema of an open database, from its tables and columns. Returns
// false for a database without tables (a new file). Throws UserError naming
// `path` for a file that is not a COLMAP database of a known schema: a
// required table missing, a layout none of the versions has, or a
// user_version newer than rgm knows. Reads only.
bool DetectSchema(sqlite3* db, const std::string& path, SchemaVersion* version);

}  // namespace rgm
