// The schemas of COLMAP 3.8 to 4.2 on the empty databases each version makes,
// kept as SQL text (tests/db/schemas/: 3.8, 3.10 and 4.2 from the real
// binaries' database_creator, 3.11, 3.12 and 4.0 from COLMAP's source):
// rgm recognises each, creates each statement for statement, writes each
// version's rows as that version does, and refuses what it does not know
// before writing anything.
#include "db/schema.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "db/database.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

std::string Fixture(const char* name) {
  return std::string(RGM_SOURCE_DIR) + "/tests/db/schemas/colmap-" + name + ".sql";
}

void ExecuteSql(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* error = nullptr;
  EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error), SQLITE_OK) << (error ? error : "");
  sqlite3_free(error);
  sqlite3_close(db);
}

// The fixture's statements as a database file.
std::string DatabaseFromFixture(const testing::TempDir& dir, const char* name, const std::string& as = "") {
  const std::string path = dir.File((as.empty() ? std::string("fixture-") + name : as) + ".db");
  ExecuteSql(path, ReadText(Fixture(name)));
  return path;
}


std::string Bytes(const std::string& path) { return ReadText(path); }

TEST(Schema, EachVersionIsCreatedAsItsOwnDatabaseAndRecognised) {
  testing::TempDir dir;
  for (SchemaVersion version : AllSchemaVersions()) {
    const DatabaseSchema& schema = SchemaFor(version);
    const std::string theirs = DatabaseFromFixture(dir, schema.name);
    const std::string ours = dir.File(std::string("rgm-") + schema.name + ".db");
    {
      Database db(ours, version);
      EXPECT_EQ(db.schema().version, version) << schema.name;
    }
    EXPECT_EQ(testing::SchemaText(ours), testing::SchemaText(theirs)) << schema.name;
    Database opened(theirs);  // the default (3.8) applies to new files only
    EXPECT_EQ(opened.schema().version, version) << schema.name;
    EXPECT_EQ(testing::SchemaText(theirs), testing::SchemaText(ours)) << schema.name << ": opening changed the schema";
  }
}

TEST(Schema, ColmapReleasesMapToTheirSchemas) {
  EXPECT_EQ(SchemaForColmapVersion("3.8"), SchemaVersion::k38);
  EXPECT_EQ(SchemaForColmapVersion("3.9.1"), SchemaVersion::k38);
  EXPECT_EQ(SchemaForColmapVersion("3.10"), SchemaVersion::k310);
  EXPECT_EQ(SchemaForColmapVersion("3.11.1"), SchemaVersion::k311);
  EXPECT_EQ(SchemaForColmapVersion("3.13.0"), SchemaVersion::k312);
  EXPECT_EQ(SchemaForColmapVersion("4.1.1"), SchemaVersion::k40);
  EXPECT_EQ(SchemaForColmapVersion("4.2.1"), SchemaVersion::k42);
  EXPECT_EQ(SchemaForColmapVersion("4.5"), SchemaVersion::k42);  // it migrates 4.2's itself
  EXPECT_THROW(SchemaForColmapVersion("3.7"), UserError);
  EXPECT_THROW(SchemaForColmapVersion("dev"), UserError);
  EXPECT_EQ(ParseSchemaName("3.13", "database_schema"), SchemaVersion::k312);
  EXPECT_THROW(ParseSchemaName("5.0", "database_schema"), UserError);
  EXPECT_EQ(DatabaseVersionNumber(4, 2, 1), 4020100);
}

void ExpectRefusedUntouched(const std::string& path, const std::string& expected) {
  const std::string before = Bytes(path);
  try {
    Database db(path);
    ADD_FAILURE() << path << " was opened";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
  EXPECT_EQ(Bytes(path), before) << path << " changed";
}

TEST(Schema, UnknownNewerAndLockedDatabasesAreRefusedBeforeAnyWrite) {
  testing::TempDir dir;
  // A newer COLMAP's database (4.3's user_version on 4.2's tables).
  const std::string newer = DatabaseFromFixture(dir, "4.2", "newer");
  ExecuteSql(newer, "PRAGMA user_version = 4030000;");
  ExpectRefusedUntouched(newer, "newer than the newest schema rgm knows");
  // Another program's SQLite file.
  const std::string other = dir.File("other.db");
  ExecuteSql(other, "CREATE TABLE photos (id INTEGER PRIMARY KEY, name TEXT); INSERT INTO photos VALUES (1, 'a');");
  ExpectRefusedUntouched(other, "no table 'cameras'");
  // COLMAP tables, but pose priors in neither place any version keeps them.
  const std::string odd = DatabaseFromFixture(dir, "3.10", "odd");
  ExecuteSql(odd, "DROP TABLE pose_priors;");
  ExpectRefusedUntouched(odd, "layout rgm does not know");
  // A database another process is writing (its write lock held).
  const std::string held = DatabaseFromFixture(dir, "4.2", "held");
  sqlite3* writer = nullptr;
  ASSERT_EQ(sqlite3_open(held.c_str(), &writer), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(writer, "BEGIN IMMEDIATE;", nullptr, nullptr, nullptr), SQLITE_OK);
  ExpectRefusedUntouched(held, "another process holds the database's write lock");
  sqlite3_exec(writer, "ROLLBACK;", nullptr, nullptr, nullptr);
  sqlite3_close(writer);
  EXPECT_NO_THROW(Database db(held));  // released: opened
}

// From 3.12 on each image rgm adds gets a frame of its camera's rig, one rig
// per camera; a database whose images have no frames (3.8's migrated by a
// newer COLMAP) gets none, as COLMAP then makes them itself.
TEST(Schema, ImagesGetFramesWhereTheSchemaHasThem) {
  testing::TempDir dir;
  for (SchemaVersion version : AllSchemaVersions()) {
    Database db(dir.File(std::string("frames-") + SchemaFor(version).name + ".db"), version);
    const int64_t c1 = db.WriteCamera(MakeCamera(2, 64, 48, 50.0)), c2 = db.WriteCamera(MakeCamera(2, 64, 48, 60.0));
    db.WriteImage({-1, "a.png", c1});
    db.WriteImage({-1, "b.png", c2});
    db.WriteImage({-1, "c.png", c1});
    EXPECT_EQ(db.NumFrames(), SchemaFor(version).frames ? 3 : 0) << SchemaFor(version).name;
  }
  // 3.8's database as COLMAP 4.2 migrates it: the new tables, empty.
  const std::string migrated = dir.File("migrated.db");
  {
    Database db(migrated, SchemaVersion::k38);
    db.WriteImage({-1, "a.png", db.WriteCamera(MakeCamera(2, 64, 48, 50.0))});
  }
  std::string sql;
  for (const std::string& statement : SchemaFor(SchemaVersion::k42).statements) {
    if (statement.find("EXISTS images") == std::string::npos) sql += statement;
  }
  ExecuteSql(migrated, "ALTER TABLE two_view_geometries ADD COLUMN camera1 BLOB; ALTER TABLE two_view_geometries ADD "
                       "COLUMN camera2 BLOB; DROP TABLE descriptors; " + sql + " PRAGMA user_version = 4020100;");
  Database db(migrated);
  EXPECT_EQ(db.schema().version, SchemaVersion::k42);
  db.WriteImage({-1, "b.png", 1});
  EXPECT_EQ(db.NumImages(), 2);
  EXPECT_EQ(db.NumFrames(), 0);
}

// COLMAP 4 reads a zero matrix or the identity pose as set: rgm writes NULL
// for them there, and keeps COLMAP 3's blobs in 3.x schemas.
TEST(Schema, UnsetGeometryIsNullInColmap4Schemas) {
  testing::TempDir dir;
  for (SchemaVersion version : {SchemaVersion::k38, SchemaVersion::k42}) {
    const std::string path = dir.File(std::string("geometry-") + SchemaFor(version).name + ".db");
    Database db(path, version);
    const int64_t c = db.WriteCamera(MakeCamera(2, 64, 48, 50.0));
    const int64_t a = db.WriteImage({-1, "a.png", c}), b = db.WriteImage({-1, "b.png", c});
    TwoViewGeometry g;
    g.config = kUncalibrated;
    g.F << 0, 0, 1, 0, 0, -2, -1, 2, 0;
    g.inlier_matches = {{0, 1}, {2, 3}};
    db.WriteTwoViewGeometry(a, b, g);
    sqlite3* raw = nullptr;
    sqlite3_open_v2(path.c_str(), &raw, SQLITE_OPEN_READONLY, nullptr);
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(raw, "SELECT F IS NULL, E IS NULL, H IS NULL, qvec IS NULL, tvec IS NULL FROM "
                            "two_view_geometries;", -1, &s, nullptr);
    ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
    const bool four = version == SchemaVersion::k42;
    EXPECT_EQ(sqlite3_column_int(s, 0), 0);
    for (int column = 1; column < 5; ++column) EXPECT_EQ(sqlite3_column_int(s, column), four ? 1 : 0) << column;
    sqlite3_finalize(s);
    sqlite3_close(raw);
    const TwoViewGeometry back = db.ReadTwoViewGeometry(a, b);
    EXPECT_TRUE(back.F.isApprox(g.F));
    EXPECT_TRUE(back.H.isZero(0));
    EXPECT_EQ(back.qvec, Eigen::Vector4d(1, 0, 0, 0));
    EXPECT_EQ(back.inlier_matches, g.inlier_matches);
  }
}

}  // namespace
}  // namespace rgm
