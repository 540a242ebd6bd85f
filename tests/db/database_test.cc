#include "db/database.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <Eigen/Geometry>
#include <fstream>
#include <set>

#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

// Table -> "column type notnull pk" list, from SQLite's own view.
std::map<std::string, std::vector<std::string>> SchemaOf(const std::string& path) {
  sqlite3* db = nullptr;
  sqlite3_open(path.c_str(), &db);
  std::map<std::string, std::vector<std::string>> schema;
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, "SELECT name, type FROM sqlite_master ORDER BY name;", -1, &s, nullptr);
  std::vector<std::pair<std::string, std::string>> objects;
  while (sqlite3_step(s) == SQLITE_ROW) {
    objects.emplace_back(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)),
                         reinterpret_cast<const char*>(sqlite3_column_text(s, 1)));
  }
  sqlite3_finalize(s);
  for (const auto& [name, type] : objects) {
    if (type != "table") {
      schema[type + ":" + name] = {};
      continue;
    }
    sqlite3_stmt* c = nullptr;
    sqlite3_prepare_v2(db, ("PRAGMA table_info(" + name + ");").c_str(), -1, &c, nullptr);
    while (sqlite3_step(c) == SQLITE_ROW) {
      schema[name].push_back(std::string(reinterpret_cast<const char*>(sqlite3_column_text(c, 1))) + " " +
                             reinterpret_cast<const char*>(sqlite3_column_text(c, 2)) + " " +
                             std::to_string(sqlite3_column_int(c, 3)) + " " + std::to_string(sqlite3_column_int(c, 5)));
    }
    sqlite3_finalize(c);
  }
  sqlite3_prepare_v2(db, "PRAGMA user_version;", -1, &s, nullptr);
  sqlite3_step(s);
  schema["user_version"] = {std::to_string(sqlite3_column_int(s, 0))};
  sqlite3_finalize(s);
  sqlite3_close(db);
  return schema;
}

TEST(Database, SchemaEqualsColmapDatabaseCreator) {
  testing::TempDir dir;
  const auto colmap = testing::RunCommand("colmap database_creator --database_path " + dir.File("colmap.db"));
  ASSERT_EQ(colmap.exit_code, 0) << "colmap database_creator failed (is COLMAP 3.8 installed?): " << colmap.output;
  const auto ours = testing::RunRgm("database_creator --database_path " + dir.File("rgm.db"));
  ASSERT_EQ(ours.exit_code, 0) << ours.output;
  const auto a = SchemaOf(dir.File("colmap.db")), b = SchemaOf(dir.File("rgm.db"));
  EXPECT_EQ(a, b);
  EXPECT_EQ(a.at("user_version"), std::vector<std::string>{"3800"});
  EXPECT_TRUE(a.count("two_view_geometries"));
}

TEST(Database, PairIdFollowsColmap) {
  EXPECT_EQ(ImagePairToPairId(1, 2), 2147483647LL * 1 + 2);
  EXPECT_EQ(ImagePairToPairId(2, 1), 2147483647LL * 1 + 2);
  const auto pair = PairIdToImagePair(ImagePairToPairId(7, 3));
  EXPECT_EQ(pair.first, 3);
  EXPECT_EQ(pair.second, 7);
}

TEST(Database, CamerasImagesKeypointsRoundTrip) {
  testing::TempDir dir;
  Database db(dir.File("db.db"));
  Camera c = MakeCamera(2, 640, 480, 768.0);
  c.prior_focal_length = true;
  const int64_t cid = db.WriteCamera(c);
  const Camera r = db.ReadCamera(cid);
  EXPECT_EQ(r.model_id, 2);
  EXPECT_EQ(r.params, (std::vector<double>{768.0, 320.0, 240.0, 0.0}));
  EXPECT_TRUE(r.prior_focal_length);
  const int64_t iid = db.WriteImage({-1, "a/b.jpg", cid});
  EXPECT_EQ(db.ReadImageWithName("a/b.jpg")->image_id, iid);
  EXPECT_FALSE(db.ReadImageWithName("missing.jpg").has_value());
  const Keypoints k = {{0.5f, 0.5f}, {10.25f, 3.75f}};
  db.WriteKeypoints(iid, k);
  EXPECT_EQ(db.ReadKeypoints(iid), k);
}

TEST(Database, MatchesAreSwappedWhenIdsAre) {
  testing::TempDir dir;
  Database db(dir.File("db.db"));
  const int64_t c = db.WriteCamera(MakeCamera(0, 10, 10, 10));
  const int64_t a = db.WriteImage({-1, "a", c}), b = db.WriteImage({-1, "b", c});
  db.WriteMatches(b, a, {{5, 1}, {6, 2}});
  // Stored with image a (the smaller id) first.
  EXPECT_EQ(db.ReadMatches(a, b), (FeatureMatches{{1, 5}, {2, 6}}));
  EXPECT_EQ(db.ReadMatches(b, a), (FeatureMatches{{5, 1}, {6, 2}}));
}

TEST(Database, TwoViewGeometryIsInvertedWhenIdsAreSwapped) {
  testing::TempDir dir;
  Database db(dir.File("db.db"));
  const int64_t c = db.WriteCamera(MakeCamera(0, 10, 10, 10));
  const int64_t a = db.WriteImage({-1, "a", c}), b = db.WriteImage({-1, "b", c});
  TwoViewGeometry g;
  g.config = kCalibrated;
  g.F << 1, 2, 3, 4, 5, 6, 7, 8, 10;
  g.E = g.F * 2;
  g.H << 2, 0, 1, 0, 3, 2, 0, 0, 1;
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  g.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
  g.tvec = Eigen::Vector3d(0.1, -0.2, 0.9);
  g.inlier_matches = {{3, 4}};
  db.WriteTwoViewGeometry(b, a, g);  // written from b's side
  const TwoViewGeometry s = db.ReadTwoViewGeometry(a, b);
  EXPECT_EQ(s.config, kCalibrated);
  EXPECT_TRUE(s.F.isApprox(g.F.transpose()));
  EXPECT_TRUE(s.E.isApprox(g.E.transpose()));
  EXPECT_TRUE(s.H.isApprox(g.H.inverse()));
  EXPECT_EQ(s.inlier_matches, (FeatureMatches{{4, 3}}));
  // The inverse pose: R^T, -R^T t.
  const Eigen::Matrix3d R = q.toRotationMatrix();
  const Eigen::Matrix3d Rs = Eigen::Quaterniond(s.qvec[0], s.qvec[1], s.qvec[2], s.qvec[3]).toRotationMatrix();
  EXPECT_TRUE(Rs.isApprox(R.transpose(), 1e-12));
  EXPECT_TRUE(s.tvec.isApprox(-R.transpose() * g.tvec, 1e-12));
  // And read back from b's side, the original.
  const TwoViewGeometry back = db.ReadTwoViewGeometry(b, a);
  EXPECT_TRUE(back.F.isApprox(g.F));
  EXPECT_TRUE(back.tvec.isApprox(g.tvec, 1e-12));
}

TEST(Database, FailedTransactionLeavesNothing) {
  testing::TempDir dir;
  Database db(dir.File("db.db"));
  const int64_t c = db.WriteCamera(MakeCamera(0, 10, 10, 10));
  try {
    DatabaseTransaction t(&db);
    db.WriteImage({-1, "a", c});
    db.WriteImage({-1, "a", c});  // UNIQUE name: throws
    t.Commit();
  } catch (const UserError&) {
  }
  EXPECT_EQ(db.NumImages(), 0);
}

TEST(Database, CorruptFileIsRefusedAndKept) {
  testing::TempDir dir;
  const std::string path = dir.File("bad.db");
  {
    std::ofstream f(path);
    f << "this is not an sqlite database, but somebody's file" << std::string(200, 'x');
  }
  EXPECT_THROW(Database db(path), UserError);
  std::ifstream f(path);
  std::string first;
  std::getline(f, first);
  EXPECT_EQ(first.rfind("this is not", 0), 0u);  // untouched
}

TEST(Database, OpensColmapDatabasesAndReusesImages) {
  testing::TempDir dir;
  ASSERT_EQ(testing::RunCommand("colmap database_creator --database_path " + dir.File("c.db")).exit_code, 0);
  Database db(dir.File("c.db"));
  const int64_t c = db.WriteCamera(MakeCamera(1, 100, 80, 90));
  db.WriteImage({-1, "x.png", c});
  EXPECT_EQ(db.NumImages(), 1);
}

}  // namespace
}  // namespace rgm
