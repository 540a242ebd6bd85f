// Bad input: one clear error line naming the problem, a non-zero exit, and
// nothing lost from the database.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include "db/database.h"
#include "synth/scene.h"
#include "tests/support/test_util.h"
#include "util/files.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

class CliErrors : public ::testing::Test {
 protected:
  void SetUp() override {
    images_ = dir_.File("images");
    fs::create_directories(images_);
    std::mt19937 rng(2);
    for (int i = 0; i < 3; ++i) cv::imwrite(images_ + "/im" + std::to_string(i) + ".png", ProceduralTexture(rng, 96));
    db_ = dir_.File("db.db");
    const auto r = testing::RunRgm("database_creator --database_path " + db_ + " --image_path " + images_);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  int64_t NumImages() { return Database(db_).NumImages(); }
  void ExpectOneError(const testing::CommandResult& r, const std::string& needle) {
    EXPECT_NE(r.exit_code, 0) << r.output;
    EXPECT_EQ(testing::CountErrorLines(r.output), 1) << r.output;
    EXPECT_NE(r.output.find(needle), std::string::npos) << "expected '" << needle << "' in: " << r.output;
  }
  testing::TempDir dir_;
  std::string images_, db_;
};

// Bad matching options fail right after parsing, naming the flag, before
// any model is loaded (the weights path here does not exist).
TEST_F(CliErrors, BadMatchingOptionsNameTheirFlag) {
  const std::string base = "match --database_path " + db_ + " --image_path " + images_ + " --Matcher.weights_path nothere ";
  ExpectOneError(testing::RunRgm(base + "--Refinement.window 4"), "--Refinement.window 4: must be odd");
  ExpectOneError(testing::RunRgm(base + "--Anchors.snap_radius 0"), "--Anchors.snap_radius 0");
  ExpectOneError(testing::RunRgm(base + "--KeypointAdjustment.max_match_error -1"),
                 "--KeypointAdjustment.max_match_error -1: must not be negative");
  ExpectOneError(testing::RunRgm(base + "--Keypoints.source corners"),
                 "--Keypoints.source must be one of anchored, sampled, got 'corners'");
  ExpectOneError(testing::RunRgm(base + "--match_type retrieval --Retrieval.num_neighbors -2"),
                 "--Retrieval.num_neighbors -2: must not be negative");
  ExpectOneError(testing::RunRgm(base + "--match_type retrieval --Retrieval.num_neighbors 0"),
                 "--Retrieval.num_neighbors 0: must be positive while --Retrieval.sequential_neighbors is 0");
  ExpectOneError(testing::RunRgm(base + "--Shard.count 2 --Shard.index 2"), "--Shard.index 2: must be in [0, --Shard.count)");
}

// The same through reconstruct, for every group (each struct's Check(), one
// path): exit 1 naming the flag, before the model is loaded (its path here
// does not exist) and before the workspace's database is created.
TEST_F(CliErrors, BadOptionsOfEveryStageFailBeforeAnythingIsLoadedOrWritten) {
  const std::string ws = dir_.File("ws_options");
  const std::string base = "reconstruct --image_path " + images_ + " --workspace_path " + ws +
                           " --Matcher.weights_path nothere ";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--Sampling.num_matches 0", "--Sampling.num_matches 0: must be positive"},
      {"--SiftMatching.max_error -1", "--SiftMatching.max_error -1: must be positive"},
      {"--Matcher.max_image_size 10", "--Matcher.max_image_size 10: must be at least 64"},
      {"--Matcher.certainty nonsense", "--Matcher.certainty must be one of auto, head, fb, both, got 'nonsense'"},
      {"--Matcher.threads -3", "--Matcher.threads -3: must not be negative"},
      {"--PoseGraph.min_num_inliers 4 --Mapper.type global", "--PoseGraph.min_num_inliers 4: must be at least 5"},
      {"--Mapper.type sideways", "--Mapper.type must be one of incremental, global, glomap, got 'sideways'"},
      {"--Mapper.type incremental --Mapper.min_modle_size 3", "--Mapper.min_modle_size: colmap mapper has no such option"},
      {"--Retriangulation.max_error 1", "--Retriangulation.max_error: a second pass of colmap's incremental models"},
      {"--BundleAdjustment.refine_focal 0", "--BundleAdjustment.refine_focal: colmap bundle_adjuster has no such option"},
      {"--ImageReader.camera_model FISHEYE9", "--ImageReader.camera_model FISHEYE9: unknown camera model (one of:"},
      {"--ImageReader.camera_params 1,2", "--ImageReader.camera_params 1,2: camera model SIMPLE_RADIAL takes 4"},
      {"--ImageReader.default_focal_length_factor 0", "--ImageReader.default_focal_length_factor 0: must be positive"},
      {"--match_type sequential --SequentialMatching.overlap 0", "--SequentialMatching.overlap 0: must be at least 1"},
      {"--match_type pairs", "--match_list_path '': must name a file for --match_type pairs"},
      {"--match_type retrieval --Retrieval.vocabulary_size 0", "--Retrieval.vocabulary_size 0: must be at least 1"},
      {"--Refinement.image_cache_mb -1", "--Refinement.image_cache_mb -1: must not be negative"},
      {"--Alignment.min_scale_change 0.5", "--Alignment.min_scale_change 0.5: must be at least 1"},
      {"--Tracks.cell_size 0", "--Tracks.cell_size 0: must be positive"},
      {"--TwoViewGeometry.max_cycle_error 0", "--TwoViewGeometry.max_cycle_error 0: must be positive"},
      {"--Retriangulation.max_error -1", "--Retriangulation.max_error -1: must not be negative"},
      {"--Mapper.type global --PoseGraph.rotation_loss_scale_deg 0", "--PoseGraph.rotation_loss_scale_deg 0: must be"},
      {"--Mapper.type global --PoseGraph.triangulation_rounds 0", "--PoseGraph.triangulation_rounds 0: must be at"},
      {"--Mapper.type global --PoseGraph.converged_centre_share -1",
       "--PoseGraph.converged_centre_share -1: must not be negative"},
      {"--Mapper.type global --PoseGraph.calibration_max_pair_error_px 0",
       "--PoseGraph.calibration_max_pair_error_px 0: must be positive"},
      {"--Mapper.type global --Mapper.min_modle_size 3", "--Mapper.min_modle_size: colmap point_triangulator has no"},
  };
  for (const auto& [flags, message] : cases) {
    const auto start = std::chrono::steady_clock::now();
    ExpectOneError(testing::RunRgm(base + flags), message);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("%-55s failed in %.2f s\n", flags.c_str(), seconds);
    EXPECT_FALSE(fs::exists(ws + "/database.db")) << flags;
  }
  // A workspace path that is a file.
  { std::ofstream(dir_.File("a_file")) << "x"; }
  ExpectOneError(testing::RunRgm("reconstruct --image_path " + images_ + " --workspace_path " + dir_.File("a_file")),
                 "a_file: --workspace_path names a file, not a folder");
}

// The map and posegraph commands check the same structs the same way.
TEST_F(CliErrors, MapAndPoseGraphOptionsNameTheirFlag) {
  const std::string ws = dir_.File("ws_map");
  ExpectOneError(testing::RunRgm("map --database_path " + db_ + " --image_path " + images_ + " --workspace_path " + ws +
                                 " --BundleAdjustment.refine_focal 0"),
                 "--BundleAdjustment.refine_focal: colmap bundle_adjuster has no such option");
  const std::string base = "posegraph --database_path " + db_ + " --output_path " + ws + " ";
  ExpectOneError(testing::RunRgm(base + "--PoseGraph.max_direction_error_deg 0"),
                 "--PoseGraph.max_direction_error_deg 0: must be positive");
  ExpectOneError(testing::RunRgm(base + "--triangulate 1"), "--image_path '': is needed by --triangulate");
  ExpectOneError(testing::RunRgm(base + "--triangulate 1 --image_path " + images_ + " --Mapper.min_modle_size 3"),
                 "--Mapper.min_modle_size: colmap point_triangulator has no such option");
  EXPECT_FALSE(fs::exists(ws));
  // A database in COLMAP 4's schema handed to colmap 3.8 (the default here):
  // named before colmap fails inside with "SQL logic error".
  const std::string db4 = dir_.File("four.db");
  ASSERT_EQ(testing::RunRgm("database_creator --database_path " + db4 + " --image_path " + images_ +
                            " --database_schema 4.2").exit_code, 0);
  ExpectOneError(testing::RunRgm("map --database_path " + db4 + " --image_path " + images_ + " --workspace_path " + ws),
                 db4 + ": a database in COLMAP 4.2's schema, which colmap 3.8");
  EXPECT_FALSE(fs::exists(ws));
}

TEST_F(CliErrors, BadTrainingOptionsNameTheirFlagBeforeAnythingIsWritten) {
  const std::string out = dir_.File("train_out");
  const std::string base = "train --output_path " + out + " ";
  ExpectOneError(testing::RunRgm(base + "--batch_size 0"), "--batch_size 0: must be at least 1");
  ExpectOneError(testing::RunRgm(base + "--height 100"), "--height 100: must be a multiple of 8");
  ExpectOneError(testing::RunRgm(base + "--stage both"), "--stage must be one of matching, uncertainty, got 'both'");
  ExpectOneError(testing::RunRgm(base + "--precision half"), "--precision must be one of float32, bfloat16, mixed, auto");
  EXPECT_FALSE(fs::exists(out));
}

// Images too small to match are refused at import, naming the file.
TEST_F(CliErrors, DegenerateImagesAreRefused) {
  cv::imwrite(images_ + "/tiny.png", cv::Mat(1, 1, CV_8UC3, cv::Scalar(1, 2, 3)));
  ExpectOneError(testing::RunRgm("database_creator --database_path " + db_ + " --image_path " + images_),
                 "tiny.png: is 1x1 pixels, too small to match (at least 32 pixels a side)");
  EXPECT_EQ(NumImages(), 3);
}

// Verify on a database that was never matched says so.
TEST_F(CliErrors, VerifyBeforeMatchingSaysWhatIsMissing) {
  ExpectOneError(testing::RunRgm("verify --database_path " + db_), "holds no keypoints or matches yet (run rgm match first)");
}

TEST_F(CliErrors, MissingImage) {
  const auto r = testing::RunRgm("pair --image1 " + images_ + "/nothere.png --image2 " + images_ +
                                 "/im0.png --output_path " + dir_.File("out") + " --Matcher.weights_path x");
  ExpectOneError(r, "nothere.png: image file does not exist");
}

TEST_F(CliErrors, UnreadableAndTruncatedImagesLeaveTheDatabaseAlone) {
  {
    std::ofstream f(images_ + "/zz_broken.jpg", std::ios::binary);
    f << "\xff\xd8\xff\xe0 not a real jpeg";
  }
  auto r = testing::RunRgm("database_creator --database_path " + db_ + " --image_path " + images_);
  ExpectOneError(r, "zz_broken.jpg: truncated JPEG");
  EXPECT_EQ(NumImages(), 3);
  fs::remove(images_ + "/zz_broken.jpg");
  // A PNG cut in half.
  const auto full = fs::file_size(images_ + "/im0.png");
  fs::copy_file(images_ + "/im0.png", images_ + "/zz_half.png");
  fs::resize_file(images_ + "/zz_half.png", full / 2);
  r = testing::RunRgm("database_creator --database_path " + db_ + " --image_path " + images_);
  ExpectOneError(r, "zz_half.png: truncated PNG");
  EXPECT_EQ(NumImages(), 3);
  // Not an image at all.
  fs::remove(images_ + "/zz_half.png");
  {
    std::ofstream f(images_ + "/zz_text.png");
    f << "hello";
  }
  r = testing::RunRgm("database_creator --database_path " + db_ + " --image_path " + images_);
  ExpectOneError(r, "zz_text.png");
  EXPECT_EQ(NumImages(), 3);
}

TEST_F(CliErrors, CorruptDatabase) {
  {
    std::ofstream f(dir_.File("corrupt.db"));
    f << std::string(4096, 'z');
  }
  const auto r = testing::RunRgm("verify --database_path " + dir_.File("corrupt.db"));
  ExpectOneError(r, "corrupt.db: not a valid COLMAP database");
  EXPECT_EQ(fs::file_size(dir_.File("corrupt.db")), 4096u);
}

TEST_F(CliErrors, PairsFileNamingUnknownImages) {
  {
    std::ofstream f(dir_.File("pairs.txt"));
    f << "im0.png im1.png\nim0.png ghost.png\n";
  }
  const auto r = testing::RunRgm("match --database_path " + db_ + " --image_path " + images_ +
                                 " --match_type pairs --match_list_path " + dir_.File("pairs.txt") +
                                 " --Matcher.weights_path " + std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw");
  ExpectOneError(r, "unknown image 'ghost.png'");
  EXPECT_EQ(Database(db_).NumMatchedPairs(), 0);
  EXPECT_EQ(NumImages(), 3);
}

TEST_F(CliErrors, ImageFolderWithNoImages) {
  fs::create_directories(dir_.File("empty"));
  const auto r = testing::RunRgm("database_creator --database_path " + dir_.File("e.db") + " --image_path " +
                                 dir_.File("empty"));
  ExpectOneError(r, "holds no images");
}

TEST_F(CliErrors, MissingColmapBinary) {
  const auto r = testing::RunRgm("map --database_path " + db_ + " --image_path " + images_ + " --workspace_path " +
                                 dir_.File("ws") + " --colmap_path /nonexistent/colmap");
  ExpectOneError(r, "colmap binary '/nonexistent/colmap' does not exist");
  EXPECT_EQ(NumImages(), 3);
}

// A second rgm on a database in use is refused, naming the holder's pid;
// once the holder is gone the database is free again.
TEST_F(CliErrors, ASecondRgmOnADatabaseInUseIsRefused) {
  {
    const FileLock held = LockDatabase(db_);
    ExpectOneError(testing::RunRgm("verify --database_path " + db_),
                   "is in use by another rgm (pid " + std::to_string(getpid()) + ", lock file " + db_ + ".lock)");
  }
  const auto r = testing::RunRgm("database_creator --database_path " + db_);
  EXPECT_EQ(r.exit_code, 0) << r.output;
}

// A workspace grows and changes: a replaced photograph (of another size) is
// matched again with its camera made anew; an added one is matched against
// the rest; pairs between unchanged images are never matched twice.
TEST_F(CliErrors, ReplacedAndAddedImagesAreMatchedAgainstTheRest) {
  // Overlapping views: shifted crops of one texture.
  const std::string images = dir_.File("overlap"), db = dir_.File("overlap.db");
  fs::create_directories(images);
  std::mt19937 rng(9);
  const cv::Mat texture = ProceduralTexture(rng, 256);
  const auto crop = [&](int x, int size) { return texture(cv::Rect(x, 20, size, size)).clone(); };
  for (int i = 0; i < 3; ++i) cv::imwrite(images + "/im" + std::to_string(i) + ".png", crop(10 * i, 128));
  ASSERT_EQ(testing::RunRgm("database_creator --database_path " + db + " --image_path " + images).exit_code, 0);
  const std::string match = "match --database_path " + db + " --image_path " + images + " --Matcher.weights_path " +
                            std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw --Matcher.max_image_size 128";
  auto r = testing::RunRgm(match);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output.find("resuming"), std::string::npos) << r.output;
  r = testing::RunRgm(match);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("matching already complete"), std::string::npos) << r.output;
  r = testing::RunRgm("verify --database_path " + db);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const size_t verified = Database(db).ReadTwoViewGeometryPairs().size();
  EXPECT_EQ(verified, 3u);

  cv::imwrite(images + "/im1.png", crop(15, 160));  // 160x160 where it was 128x128
  r = testing::RunRgm(match);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("im1.png: the file changed since it was matched; its 2 cached pairs are matched again"),
            std::string::npos) << r.output;
  EXPECT_NE(r.output.find("camera 2 made again for the new size"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("resuming: 1 of 3 pairs already matched"), std::string::npos) << r.output;
  {
    Database d(db);
    const Camera camera = d.ReadCamera(d.ReadImageWithName("im1.png")->camera_id);
    EXPECT_EQ(camera.width, 160);
    EXPECT_EQ(camera.height, 160);
    // Keypoints were written again: the old geometries are gone (verify makes them anew).
    EXPECT_EQ(d.ReadTwoViewGeometryPairs().size(), 0u);
  }

  cv::imwrite(images + "/im3.png", crop(40, 128));
  ASSERT_EQ(testing::RunRgm("database_creator --database_path " + db + " --image_path " + images).exit_code, 0);
  r = testing::RunRgm(match);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("resuming: 3 of 6 pairs already matched"), std::string::npos) << r.output;
  EXPECT_EQ(Database(db).NumMatchedPairs(), 6);
  // A photograph removed from the folder is named, before any matching.
  fs::remove(images + "/im3.png");
  ExpectOneError(testing::RunRgm(match), "im3.png: image file does not exist, but the database");
}

// Whether a process is running (a zombie that nobody reaps is not).
bool Running(pid_t pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(stat, line)) return false;
  const auto close = line.rfind(')');
  return close != std::string::npos && close + 2 < line.size() && line[close + 2] != 'Z' && line[close + 2] != 'X';
}

// rgm killed (SIGKILL, or SIGTERM) while colmap runs: colmap dies with it
// instead of writing on into the workspace. A stand-in colmap that records
// its pid and sleeps.
TEST_F(CliErrors, NoColmapOutlivesAKilledRgm) {
  const std::string fake = dir_.File("fake_colmap.sh"), pid_file = dir_.File("colmap.pid");
  {
    std::ofstream f(fake);
    f << "#!/bin/sh\necho $$ > " << pid_file << "\nexec sleep 60\n";
  }
  fs::permissions(fake, fs::perms::owner_all);
  for (const int signal : {SIGKILL, SIGTERM}) {
    fs::remove(pid_file);
    const std::string ws = dir_.File("ws" + std::to_string(signal));
    const pid_t rgm = fork();
    ASSERT_GE(rgm, 0);
    if (rgm == 0) {
      const std::string log = dir_.File("rgm" + std::to_string(signal) + ".log");
      freopen(log.c_str(), "w", stdout);
      freopen(log.c_str(), "a", stderr);
      execl(RGM_BINARY, RGM_BINARY, "map", "--database_path", db_.c_str(), "--image_path", images_.c_str(),
            "--workspace_path", ws.c_str(), "--colmap_path", fake.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    pid_t colmap = 0;
    for (int i = 0; i < 200 && colmap == 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      std::ifstream f(pid_file);
      if (!(f >> colmap)) colmap = 0;
    }
    ASSERT_GT(colmap, 0) << "the stand-in colmap never started";
    ASSERT_TRUE(Running(colmap));
    kill(rgm, signal);
    int status;
    waitpid(rgm, &status, 0);
    bool gone = false;
    for (int i = 0; i < 60 && !gone; ++i) {
      gone = !Running(colmap);
      if (!gone) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    EXPECT_TRUE(gone) << "colmap (pid " << colmap << ") outlived rgm killed by signal " << signal;
    if (!gone) kill(colmap, SIGKILL);
  }
}

TEST_F(CliErrors, UnknownOptionAndMissingRequiredOption) {
  ExpectOneError(testing::RunRgm("verify --database_path " + db_ + " --nonsense 3"), "unknown option --nonsense");
  ExpectOneError(testing::RunRgm("verify"), "missing required option --database_path");
}

}  // namespace
}  // namespace rgm

namespace rgm {
namespace {

// `rgm --version`: the program's version and what it runs on, exit 0.
TEST(Cli, VersionNamesTheProgramAndItsLibraries) {
  const auto r = testing::RunRgm("--version");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("rgm " RGM_TEST_VERSION), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("LibTorch "), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("OpenCV "), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("built from "), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("rgm_small.rgmw (preset small, step "), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("checksum none"), std::string::npos) << r.output;
  // LibTorch's float32 products go to OpenBLAS where it is installed (scripts/install_deps.sh), not to
  // ATLAS's libf77blas, which Ceres's link line names too and which the dynamic linker once found first.
  EXPECT_NE(r.output.find("BLAS (float32 products): "), std::string::npos) << r.output;
  if (std::ifstream("/usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3")) {
    EXPECT_NE(r.output.find("openblas"), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("atlas"), std::string::npos) << r.output;
  }
}

}  // namespace
}  // namespace rgm
