// Each cell of the README's table of COLMAP versions, against the real
// binaries: Debian 12's colmap 3.8, Debian 13's 3.10 and Debian unstable's
// 4.2.1, the last two installed by scripts/install_colmap.sh (ctest runs it
// first, as the fixture colmap_versions). On one small rendered scene whose
// true cameras are known: rgm's database mapped by that version; rgm's matches
// added to that version's feature_extractor database; rgm reconstruct driving
// that version, incremental, global and (4.2) GLOMAP, rerun and resumed;
// sharded matching on that version's schema; rgm posegraph on that version's
// SIFT database.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cstdlib>
#include <filesystem>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <regex>

#include "db/database.h"
#include "sfm/metrics.h"
#include "sfm/model_io.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_scene.h"
#include "tests/support/test_util.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

struct Version {
  const char* name;     // "3.8"
  const char* wrapper;  // the binary's name ("colmap" is Debian 12's)
  SchemaVersion schema;
};

std::ostream& operator<<(std::ostream& out, const Version& v) { return out << "COLMAP " << v.name; }

// The binary of a version: Debian 12's colmap on PATH, or the installer's
// wrapper in $RGM_COLMAP_BIN (default /usr/local/bin).
std::string Binary(const Version& v) {
  if (std::string(v.wrapper) == "colmap") return "colmap";
  const char* dir = std::getenv("RGM_COLMAP_BIN");
  return (fs::path(dir ? dir : "/usr/local/bin") / v.wrapper).string();
}

class ColmapVersions : public ::testing::TestWithParam<Version> {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    images_ = dir_->File("images");
    data_ = new testing::SyntheticDataset(
        testing::RenderDataset(TestScene(11), ArcCameras(7, 320, 240, 5.0, 60.0, 1.0), images_));
  }
  static void TearDownTestSuite() {
    delete data_;
    delete dir_;
  }
  void SetUp() override {
    binary_ = Binary(GetParam());
    ASSERT_TRUE(binary_ == "colmap" || fs::exists(binary_))
        << binary_ << " is missing: install it with scripts/install_colmap.sh " << GetParam().name
        << " (ctest runs it as the fixture of these tests)";
    work_ = dir_->File(std::string("v") + GetParam().name);
    fs::create_directories(work_);
  }
  std::string Colmap(const std::string& arguments) const { return binary_ + " " + arguments; }
  // Matching options for small images and one thread.
  static std::string Small() { return " --Matcher.max_image_size 192 --Matcher.threads 1"; }

  // The model registers every image, each within 1 degree and 2 % of the
  // scene of its true pose.
  static void ExpectTrueCameras(const std::string& model_path) { ExpectTrueCameras(model_path, data_->ground_truth); }
  static void ExpectTrueCameras(const std::string& model_path, const Model& ground_truth) {
    ASSERT_TRUE(fs::exists(model_path)) << model_path;
    const AbsoluteErrors errors = CompareToGroundTruth(ReadModel(model_path), ground_truth);
    ASSERT_EQ(errors.registered, 7) << model_path;
    for (size_t i = 0; i < errors.rotation_deg.size(); ++i) {
      EXPECT_LT(errors.rotation_deg[i], 1.0) << model_path << " image " << i;
      EXPECT_LT(errors.centre_error[i], 0.02 * errors.scene_size) << model_path << " image " << i;
    }
  }

  static testing::TempDir* dir_;
  static testing::SyntheticDataset* data_;
  static std::string images_;
  std::string binary_, work_;
};
testing::TempDir* ColmapVersions::dir_ = nullptr;
testing::SyntheticDataset* ColmapVersions::data_ = nullptr;
std::string ColmapVersions::images_;


int64_t Count(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* s = nullptr;
  int64_t count = -1;
  if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW) {
    count = sqlite3_column_int64(s, 0);
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return count;
}

TEST_P(ColmapVersions, DatabaseCreatorMakesThatVersionsSchema) {
  const auto theirs = testing::RunCommand(Colmap("database_creator --database_path " + work_ + "/colmap.db"));
  ASSERT_EQ(theirs.exit_code, 0) << theirs.output;
  const auto ours = testing::RunRgm("database_creator --database_path " + work_ + "/rgm.db --colmap_path " + binary_);
  ASSERT_EQ(ours.exit_code, 0) << ours.output;
  EXPECT_EQ(testing::SchemaText(work_ + "/rgm.db"), testing::SchemaText(work_ + "/colmap.db"));
  EXPECT_EQ(Database(work_ + "/rgm.db").schema().version, GetParam().schema);
  // Images added to the database that version's database_creator made (4.2's
  // once failed: "table images has no column named prior_qw"): from 3.12 on
  // each with its frame of its camera's rig, as that version's
  // feature_extractor writes them.
  const auto added = testing::RunRgm("database_creator --database_path " + work_ + "/colmap.db --image_path " +
                                     images_ + " --ImageReader.single_camera 1");
  ASSERT_EQ(added.exit_code, 0) << added.output;
  Database db(work_ + "/colmap.db");
  EXPECT_EQ(db.NumImages(), 7);
  EXPECT_EQ(db.NumFrames(), db.schema().frames ? 7 : 0);
  if (db.schema().frames) {
    EXPECT_EQ(Count(work_ + "/colmap.db",
                    "SELECT COUNT(*) FROM images JOIN frame_data ON data_id = image_id AND sensor_id = camera_id AND "
                    "sensor_type = 0 JOIN frames USING (frame_id) JOIN rigs USING (rig_id) "
                    "WHERE ref_sensor_id = camera_id AND ref_sensor_type = 0;"),
              7);
  }
  EXPECT_EQ(testing::SchemaText(work_ + "/colmap.db"), testing::SchemaText(work_ + "/rgm.db"));  // the schema as it was
}

// rgm reconstruct driving that version: the database in its schema, the
// incremental mapper's options under its names; a rerun resumes (no pair
// matched again) and the global paths (rgm's, the default, and GLOMAP)
// map the same database.
TEST_P(ColmapVersions, ReconstructDrivesThatVersion) {
  const std::string ws = work_ + "/reconstruct";
  const std::string line = "reconstruct --image_path " + images_ + " --workspace_path " + ws + " --colmap_path " +
                           binary_ + " --ImageReader.single_camera 1" + Small();
  auto r = testing::RunRgm(line + " --Mapper.type incremental");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(Database(ws + "/database.db").schema().version >= GetParam().schema, true);
  ExpectTrueCameras(ws + "/sparse/0");
  // That version's model files (COLMAP 4's rigs.bin and frames.bin beside
  // the usual ones) read by rgm eval too.
  EXPECT_EQ(fs::exists(ws + "/sparse/0/frames.bin"), GetParam().schema >= SchemaVersion::k40);
  WriteTextModel(data_->ground_truth, work_ + "/gt");
  r = testing::RunRgm("eval sfm --model_path " + ws + "/sparse/0 --gt_path " + work_ + "/gt");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(std::regex_search(r.output, std::regex("registered images: 7 / 7"))) << r.output;
  r = testing::RunRgm(line);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("global path |"), std::string::npos) << "the default mapper is not the global path:\n"
                                                                << r.output;
  EXPECT_TRUE(std::regex_search(r.output, std::regex("0 pairs? to match|nothing to do")))
      << "the rerun matched again:\n" << r.output;
  ExpectTrueCameras(ws + "/sparse/0");
  if (GetParam().schema >= SchemaVersion::k40) {
    r = testing::RunRgm(line + " --Mapper.type glomap");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    ExpectTrueCameras(ws + "/sparse/0");
    EXPECT_FALSE(fs::exists(ws + "/glomap_database.db"));
  } else {
    r = testing::RunRgm(line + " --Mapper.type glomap");
    EXPECT_NE(r.exit_code, 0);
    EXPECT_NE(r.output.find("has no global_mapper"), std::string::npos) << r.output;
  }
}

// A workspace of 5 views given the other 2: that version's mapper extends
// the model (--input_path; COLMAP 4 reads the carried model without rigs
// and frames files and writes them).
TEST_P(ColmapVersions, ModelGrowsWithThatVersion) {
  const std::string images = work_ + "/growing", ws = work_ + "/grow";
  fs::create_directories(images);
  for (size_t k = 0; k < 5; ++k) fs::copy_file(images_ + "/" + data_->names[k], images + "/" + data_->names[k]);
  const std::string line = "reconstruct --image_path " + images + " --workspace_path " + ws + " --colmap_path " +
                           binary_ + " --ImageReader.single_camera 1" + Small();
  auto r = testing::RunRgm(line);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(ReadModel(ws + "/sparse/0").images.size(), 5u);
  for (size_t k = 5; k < 7; ++k) fs::copy_file(images_ + "/" + data_->names[k], images + "/" + data_->names[k]);
  r = testing::RunRgm(line);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("extending the model of 5 images with the 2 images"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("2 of 2 images added"), std::string::npos) << r.output;
  ExpectTrueCameras(ws + "/sparse/0");
}

// rgm's keypoints and matches in the database that version's
// feature_extractor made (its rigs and frames kept), mapped by its mapper;
// sharded matching and its merge on that schema.
TEST_P(ColmapVersions, MatchesGoIntoThatVersionsFeatureExtractorDatabase) {
  const std::string db = work_ + "/sift.db";
  auto r = testing::RunCommand(Colmap("feature_extractor --database_path " + db + " --image_path " + images_ +
                                      " --ImageReader.single_camera 1 --" +
                                      (GetParam().schema >= SchemaVersion::k40 ? "FeatureExtraction" : "SiftExtraction") +
                                      ".use_gpu 0"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const SchemaVersion theirs = Database(db).schema().version;
  for (int i = 0; i < 2; ++i) {
    r = testing::RunRgm("match --database_path " + db + " --image_path " + images_ + " --overwrite_keypoints 1" +
                        Small() + " --Shard.count 2 --Shard.index " + std::to_string(i));
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  r = testing::RunRgm("merge_shards --database_path " + db + " --image_path " + images_ + " --overwrite_keypoints 1" +
                      Small() + " --shard_paths " + db + ".shard-0-of-2," + db + ".shard-1-of-2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = testing::RunRgm("verify --database_path " + db);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(Database(db).schema().version, theirs);  // rgm keeps the schema it found
  fs::create_directories(work_ + "/sift_sparse");
  r = testing::RunCommand(Colmap("mapper --database_path " + db + " --image_path " + images_ + " --output_path " +
                                 work_ + "/sift_sparse --Mapper.min_model_size 3"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectTrueCameras(LargestModel(work_ + "/sift_sparse"));
}

// rgm posegraph on that version's own SIFT database (feature_extractor and
// exhaustive_matcher), then its point_triangulator. The same views at
// 640 x 480: at 320 x 240 SIFT verifies some pairs with 20-45 inliers, and
// COLMAP 3.8 and 3.10 verify differently from run to run (even on one
// thread), so pairs crossed the pose graph's 30-inlier edge threshold at
// random and an image dropped out in about one run of four.
TEST_P(ColmapVersions, PosegraphReadsThatVersionsSiftDatabase) {
  const std::string db = work_ + "/sift_only.db", images = work_ + "/sift_images";
  const testing::SyntheticDataset sift =
      testing::RenderDataset(TestScene(11), ArcCameras(7, 640, 480, 5.0, 60.0, 1.0), images);
  const std::string section = GetParam().schema >= SchemaVersion::k40 ? "Feature" : "Sift";
  auto r = testing::RunCommand(Colmap("feature_extractor --database_path " + db + " --image_path " + images +
                                      " --ImageReader.single_camera 1 --" + section + "Extraction.use_gpu 0"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = testing::RunCommand(Colmap("exhaustive_matcher --database_path " + db + " --" + section + "Matching.use_gpu 0"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = testing::RunRgm("posegraph --database_path " + db + " --image_path " + images + " --output_path " + work_ +
                      "/posegraph --triangulate 1 --colmap_path " + binary_);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectTrueCameras(work_ + "/posegraph/sparse/0", sift.ground_truth);
}

// Doubles of a blob column (or the REAL columns given), per image name.
std::map<std::string, std::vector<double>> Priors(const std::string& path, const std::string& sql) {
  std::map<std::string, std::vector<double>> priors;
  sqlite3* db = nullptr;
  sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* s = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr), SQLITE_OK) << sqlite3_errmsg(db);
  while (sqlite3_step(s) == SQLITE_ROW) {
    auto& values = priors[reinterpret_cast<const char*>(sqlite3_column_text(s, 0))];
    for (int c = 1; c < sqlite3_column_count(s); ++c) {
      if (sqlite3_column_type(s, c) == SQLITE_BLOB) {
        const double* d = static_cast<const double*>(sqlite3_column_blob(s, c));
        values.insert(values.end(), d, d + sqlite3_column_bytes(s, c) / sizeof(double));
      } else {
        values.push_back(sqlite3_column_double(s, c));
      }
    }
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return priors;
}

// EXIF GPS positions go in as that version's feature_extractor puts them.
TEST_P(ColmapVersions, GpsPriorsAsThatVersionKeepsThem) {
  const std::string folder = work_ + "/gps";
  fs::create_directories(folder);
  const double positions[3][3] = {{47.37625, 8.5475, 408.25}, {47.3763, 8.5476, 409.5}, {-33.8568, -151.2153, -2.5}};
  for (int i = 0; i < 3; ++i) {
    std::vector<uchar> jpeg;
    cv::imencode(".jpg", cv::imread(images_ + "/" + data_->names[i]), jpeg);
    testing::WriteJpegWithGps(folder + "/gps" + std::to_string(i) + ".jpg", std::string(jpeg.begin(), jpeg.end()),
                              positions[i][0], positions[i][1], positions[i][2]);
  }
  const std::string section = GetParam().schema >= SchemaVersion::k40 ? "Feature" : "Sift";
  auto r = testing::RunCommand(Colmap("feature_extractor --database_path " + work_ + "/gps_colmap.db --image_path " +
                                      folder + " --ImageReader.single_camera 1 --" + section + "Extraction.use_gpu 0"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = testing::RunRgm("database_creator --database_path " + work_ + "/gps_rgm.db --image_path " + folder +
                      " --ImageReader.single_camera 1 --colmap_path " + binary_);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("3 EXIF GPS positions"), std::string::npos) << r.output;
  const std::string sql =
      GetParam().schema == SchemaVersion::k38
          ? "SELECT name, prior_tx, prior_ty, prior_tz FROM images;"
          : GetParam().schema >= SchemaVersion::k40
                ? "SELECT name, position, position_covariance, gravity, coordinate_system, corr_sensor_type FROM "
                  "pose_priors JOIN images ON corr_data_id = image_id AND corr_sensor_id = camera_id;"
                : "SELECT name, position, coordinate_system FROM pose_priors JOIN images USING (image_id);";
  const auto theirs = Priors(work_ + "/gps_colmap.db", sql), ours = Priors(work_ + "/gps_rgm.db", sql);
  ASSERT_EQ(theirs.size(), 3u);
  ASSERT_EQ(ours.size(), 3u);
  for (const auto& [name, values] : theirs) {
    ASSERT_EQ(ours.at(name).size(), values.size()) << name;
    for (size_t k = 0; k < values.size(); ++k) {
      double expected = values[k];
      // COLMAP before 4.0 ignores GPSAltitudeRef, so below sea level comes out
      // above it (its Bitmap::ExifAltitude); rgm reads it, as 4.x does.
      if (k == 2 && name == "gps2.jpg" && GetParam().schema < SchemaVersion::k40) expected = -expected;
      if (std::isnan(expected)) EXPECT_TRUE(std::isnan(ours.at(name)[k])) << name << " " << k;
      else EXPECT_NEAR(ours.at(name)[k], expected, 1e-9) << name << " " << k;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Real, ColmapVersions,
                         ::testing::Values(Version{"3.8", "colmap", SchemaVersion::k38},
                                           Version{"3.10", "colmap-3.10", SchemaVersion::k310},
                                           Version{"4.2", "colmap-4.2", SchemaVersion::k42}),
                         [](const ::testing::TestParamInfo<Version>& info) {
                           std::string name = std::string("Colmap") + info.param.name;
                           name.erase(std::remove(name.begin(), name.end(), '.'), name.end());
                           return name;
                         });

}  // namespace
}  // namespace rgm
