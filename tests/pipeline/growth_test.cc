// Models that grow: a workspace reconstructed from part of a rendered scene,
// then given the rest, extends its model (colmap mapper --input_path) on the
// rerun; the old images keep their poses within a stated bound, every image
// lands on its true camera, reruns killed while matching and while mapping
// keep the model in use and end with the database of an uninterrupted one,
// and --Mapper.from_scratch 1 maps every image again.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <thread>

#include "sfm/metrics.h"
#include "sfm/model_carry.h"
#include "sfm/model_io.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_scene.h"
#include "tests/support/test_util.h"
#include "util/json.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

void ExpectTrueCameras(const Model& model, const Model& truth, size_t images, const std::string& what,
                       double max_centre_share = 0.02) {
  const AbsoluteErrors e = CompareToGroundTruth(model, truth);
  ASSERT_EQ(e.registered, static_cast<int>(images)) << what;
  for (size_t i = 0; i < e.rotation_deg.size(); ++i) {
    EXPECT_LT(e.rotation_deg[i], 1.0) << what << ": " << e.names[i];
    EXPECT_LT(e.centre_error[i], max_centre_share * e.scene_size) << what << ": " << e.names[i];
  }
}

TEST(ModelCarry, ObservationsMoveToTheNearestKeypointAndLonelyPointsGo) {
  Model model;
  for (int64_t id : {1, 2}) {
    ModelImage im;
    im.image_id = id;
    im.camera_id = 1;
    im.name = std::to_string(id) + ".png";
    im.points2D = {{10, 10}, {50, 50}, {90, 90}};
    im.point3D_ids = {7, 8, -1};
    model.images[id] = im;
  }
  model.points.push_back({7, Eigen::Vector3d(0, 0, 1), Eigen::Vector3i::Zero(), 0.5, 2, {{1, 0}, {2, 0}}});
  model.points.push_back({8, Eigen::Vector3d(1, 0, 1), Eigen::Vector3i::Zero(), 0.5, 2, {{1, 1}, {2, 1}}});
  // Image 1: point 7's keypoint moved by 0.5 px and now second; point 8's
  // keypoint gone (nearest 5 px off). Image 2: both within 1 px.
  std::map<int64_t, Keypoints> keypoints = {{1, {{55, 55}, {10.5f, 10}, {90, 90}}}, {2, {{50.4f, 50}, {10, 10.6f}}}};
  CarryStats stats;
  const Model carried = CarryOntoKeypoints(model, keypoints, 2.0, &stats);
  EXPECT_EQ(stats.observations, 4);
  EXPECT_EQ(stats.carried, 2);  // point 8 kept one observation only: dropped
  EXPECT_EQ(stats.points_kept, 1);
  ASSERT_EQ(carried.points.size(), 1u);
  EXPECT_EQ(carried.points[0].point3D_id, 7);
  const std::vector<std::pair<int64_t, int>> track = {{1, 1}, {2, 1}};
  EXPECT_EQ(carried.points[0].track, track);
  EXPECT_EQ(carried.images.at(1).points2D.size(), 3u);
  EXPECT_EQ(carried.images.at(1).point3D_ids, (std::vector<int64_t>{-1, 7, -1}));
  EXPECT_EQ(carried.images.at(2).point3D_ids, (std::vector<int64_t>{-1, 7}));
  EXPECT_NEAR(stats.mean_shift_px, 0.55, 1e-5);
}

TEST(ModelCarry, PoseChangeIsZeroUnderASimilarityAndSeesAMovedCamera) {
  Model before;
  for (int k = 0; k < 5; ++k) {  // along a line: centres alone would leave the rotation free
    ModelImage im;
    im.image_id = k + 1;
    im.name = std::to_string(k);
    im.tvec = Eigen::Vector3d(-k, 0.1 * k, 3);
    before.images[im.image_id] = im;
  }
  Model after = before;
  const Eigen::Matrix3d S = Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, 1, 0.3).normalized()).toRotationMatrix();
  for (auto& [id, im] : after.images) {  // x' = 2 S x + (1, 2, 3)
    const Eigen::Vector3d c = 2 * S * im.Center() + Eigen::Vector3d(1, 2, 3);
    const Eigen::Matrix3d R = im.R() * S.transpose();
    const Eigen::Quaterniond q(R);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = -R * c;
  }
  PoseChange c = ComparePoses(before, after);
  EXPECT_EQ(c.images, 5);
  EXPECT_LT(c.max_rotation_deg, 1e-6);
  EXPECT_LT(c.max_centre_share, 1e-9);
  // One camera turned by 2 degrees about its centre.
  ModelImage& moved = after.images.at(3);
  const Eigen::Vector3d centre = moved.Center();
  const Eigen::Matrix3d R = Eigen::AngleAxisd(2.0 * M_PI / 180, Eigen::Vector3d::UnitY()) * moved.R();
  const Eigen::Quaterniond q(R);
  moved.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
  moved.tvec = -R * centre;
  c = ComparePoses(before, after);
  EXPECT_NEAR(c.max_rotation_deg, 2.0 * 4 / 5, 0.2);  // the chordal mean takes a fifth of it
  EXPECT_LT(c.median_rotation_deg, 0.5);
}

TEST(Growth, AddedImagesExtendTheModelAndTheOldPosesStay) {
  testing::TempDir dir;
  const std::string all = dir.File("all"), images = dir.File("images"), ws = dir.File("ws");
  const testing::SyntheticDataset data =
      testing::RenderDataset(TestScene(11), ArcCameras(9, 320, 240, 5.0, 80.0, 1.0), all);
  fs::create_directories(images);
  for (size_t k = 0; k < 6; ++k) fs::copy_file(all + "/" + data.names[k], images + "/" + data.names[k]);
  const std::string args = "reconstruct --image_path " + images + " --workspace_path " + ws +
                           " --ImageReader.single_camera 1 --Matcher.max_image_size 256 --Matcher.threads 1";
  const auto first = testing::RunRgm(args);
  ASSERT_EQ(first.exit_code, 0) << first.output;
  const Model before = ReadModel(ws + "/sparse/0");
  ExpectTrueCameras(before, data.ground_truth, 6, "the first 6 images");

  for (size_t k = 6; k < data.names.size(); ++k) fs::copy_file(all + "/" + data.names[k], images + "/" + data.names[k]);
  // The same workspace grown without interruption, beside it.
  const std::string straight = dir.File("straight");
  fs::copy(ws, straight, fs::copy_options::recursive);
  const auto uninterrupted = testing::RunRgm(args.substr(0, args.find(" --workspace_path")) + " --workspace_path " +
                                             straight + args.substr(args.find(" --ImageReader")));
  ASSERT_EQ(uninterrupted.exit_code, 0) << uninterrupted.output;
  // Reruns killed as they match the new pairs, then as the mapper extends
  // the model: the model in use stays whole each time.
  const std::vector<std::string> argv = {"reconstruct", "--image_path", images, "--workspace_path", ws,
                                         "--ImageReader.single_camera", "1", "--Matcher.max_image_size", "256",
                                         "--Matcher.threads", "1"};
  int kills = 0;
  for (const char* moment : {"matching [", "running colmap mapper on the model"}) {
    const std::string log = dir.File("killed" + std::to_string(kills) + ".log");
    const pid_t pid = testing::SpawnRgm(argv, log);
    ASSERT_GE(pid, 0);
    int status = 0;
    bool finished = false;
    while (!finished && testing::ReadFileText(log).find(moment) == std::string::npos) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      finished = waitpid(pid, &status, WNOHANG) == pid;
    }
    ASSERT_FALSE(finished) << "the rerun ended before '" << moment << "'; log " << log;
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    ++kills;
    EXPECT_EQ(ReadModel(ws + "/sparse/0").images.size(), 6u) << "after the kill at '" << moment << "'";
  }
  const auto grown = testing::RunRgm(args);
  ASSERT_EQ(grown.exit_code, 0) << grown.output;
  EXPECT_NE(grown.output.find("extending the model of 6 images with the 3 images"), std::string::npos) << grown.output;
  const Model after = ReadModel(ws + "/sparse/0");
  // colmap mapper extends the 6-view model into one of two models from run to
  // run: the global path's Ceres solves sum on several threads, so its input
  // differs in the 7th-8th digit, and on this arc of 320 x 240 views the
  // extension amplifies that. Both keep the old poses (below); the second has
  // its centres up to 2.5 % of the scene off (7 of 16 runs under ctest -j2,
  // and a fresh clone's -j1 run; BENCHMARKS.md: the solves on one thread, not kept).
  ExpectTrueCameras(after, data.ground_truth, 9, "the grown model", 0.03);
  const PoseChange change = ComparePoses(before, after);
  EXPECT_EQ(change.images, 6);
  std::printf("old images moved by at most %.3f degrees and %.3f %% of the scene\n", change.max_rotation_deg,
              100 * change.max_centre_share);
  EXPECT_LT(change.max_rotation_deg, 0.3);
  EXPECT_LT(change.max_centre_share, 0.01);
  const JsonValue report = ParseJson(testing::ReadFileText(ws + "/report.json"), "report.json");
  const JsonValue* extended = report.Find("extended_model");
  ASSERT_NE(extended, nullptr);
  EXPECT_EQ(extended->Number("images_before"), 6);
  EXPECT_EQ(extended->Number("images_added"), 3);
  EXPECT_GT(extended->Number("observations_carried"), 0.9 * extended->Number("observations_before"));
  // The killed and resumed reruns end with the uninterrupted one's database.
  EXPECT_EQ(testing::DumpDatabase(ws + "/database.db"), testing::DumpDatabase(straight + "/database.db"));
  EXPECT_EQ(ReadModel(straight + "/sparse/0").images.size(), 9u);

  // The workspace complete, a repeat maps again from scratch, and so does the flag.
  const auto scratch = testing::RunRgm(args + " --Mapper.from_scratch 1");
  ASSERT_EQ(scratch.exit_code, 0) << scratch.output;
  EXPECT_EQ(scratch.output.find("extending the model"), std::string::npos);
  ExpectTrueCameras(ReadModel(ws + "/sparse/0"), data.ground_truth, 9, "mapped from scratch");
  EXPECT_EQ(ParseJson(testing::ReadFileText(ws + "/report.json"), "report.json").Find("extended_model"), nullptr);
}

}  // namespace
}  // namespace rgm
