// rgm localize and masks, end to end with the shipped model on rendered
// scenes: queries posed against a model of the other views (within a stated
// bound of their true cameras, their focal length estimated, the model
// untouched), a query that cannot be posed named with why, and a masked
// half of an image left without keypoints while the scene still registers.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <opencv2/imgcodecs.hpp>

#include "pipeline/localize.h"
#include "sfm/metrics.h"
#include "sfm/model_io.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_scene.h"
#include "tests/support/test_util.h"
#include "util/hash.h"
#include "util/image_io.h"
#include "util/json.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

// Each image's keypoints from a database, by name.
std::map<std::string, std::vector<std::array<float, 2>>> KeypointsByName(const std::string& path) {
  std::map<std::string, std::vector<std::array<float, 2>>> out;
  sqlite3* db = nullptr;
  sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, "SELECT images.name, keypoints.rows, keypoints.cols, keypoints.data FROM keypoints JOIN images "
                         "ON images.image_id = keypoints.image_id", -1, &s, nullptr);
  while (sqlite3_step(s) == SQLITE_ROW) {
    const std::string name = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    const int rows = sqlite3_column_int(s, 1), cols = sqlite3_column_int(s, 2);
    const float* data = static_cast<const float*>(sqlite3_column_blob(s, 3));
    auto& list = out[name];
    for (int r = 0; r < rows; ++r) list.push_back({data[r * cols], data[r * cols + 1]});
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return out;
}

const char* kSmall = " --Matcher.max_image_size 256 --Matcher.threads 1";

TEST(Localize, QueriesPosedAgainstTheModelOfTheOtherViews) {
  testing::TempDir dir;
  const std::string all = dir.File("all"), images = dir.File("images"), queries = dir.File("queries");
  const testing::SyntheticDataset data =
      testing::RenderDataset(TestScene(11), ArcCameras(11, 320, 240, 5.0, 60.0, 1.0), all);
  fs::create_directories(images);
  fs::create_directories(queries);
  // Views 0, 2, ..., 10 are the model; 1, 3, ..., 9 are queries between them.
  for (size_t k = 0; k < data.names.size(); ++k) {
    fs::copy_file(all + "/" + data.names[k], (k % 2 ? queries : images) + "/" + data.names[k]);
  }
  // A query of another camera (a wider lens, between views 4 and 6), and a
  // photograph of nothing, a flat grey one.
  {
    const auto arc = ArcCameras(11, 320, 240, 5.0, 60.0, 1.0);
    const Eigen::Vector3d centre = arc[5].Center();
    const auto wide = PinholeCamera::LookAt(centre, Eigen::Vector3d(0, 0.1, 0.6), 0.0, 320, 240, 0.7 * 320);
    const testing::SyntheticDataset other = testing::RenderDataset(TestScene(11), {wide}, dir.File("wide"));
    fs::copy_file(dir.File("wide/" + other.names[0]), queries + "/wide.png");
  }
  // View 5 again as a JPEG whose EXIF says 32 mm (35 mm equivalent): 292.6 px,
  // 1.4 % from the model camera's self-calibrated focal length.
  {
    std::vector<uchar> jpeg;
    cv::imencode(".jpg", cv::imread(all + "/" + data.names[5]), jpeg, {cv::IMWRITE_JPEG_QUALITY, 95});
    testing::WriteJpegWithFocal35(queries + "/view_05_exif.jpg", std::string(jpeg.begin(), jpeg.end()), 32);
  }
  cv::imwrite(queries + "/zz_blank.png", cv::Mat(240, 320, CV_8UC3, cv::Scalar(128, 128, 128)));
  // The model by colmap's incremental mapper: on these six 320 x 240 views
  // the global path's shared focal length comes out at 291.2 px against the
  // true 288 (the incremental mapper's 288.7), and the queries between the
  // views, posed against its points, drift to 1.2 degrees and 3.7 % of the
  // arc at its end (with the incremental model 0.3-0.4 degrees).
  const std::string ws = dir.File("ws");
  const auto built = testing::RunRgm("reconstruct --image_path " + images + " --workspace_path " + ws +
                                     " --ImageReader.single_camera 1 --Mapper.type incremental" + kSmall);
  ASSERT_EQ(built.exit_code, 0) << built.output;
  const std::string model_files = testing::ReadFileText(ws + "/sparse/0/images.bin") + testing::ReadFileText(ws + "/sparse/0/points3D.bin");
  const Model model = ReadModel(ws + "/sparse/0");
  ASSERT_EQ(model.images.size(), 6u);
  {
    const AbsoluteErrors e = CompareToGroundTruth(model, data.ground_truth);
    for (size_t i = 0; i < e.names.size(); ++i) {
      std::printf("model %s: %.3f degrees, %.3f %% of the scene\n", e.names[i].c_str(), e.rotation_deg[i],
                  100 * e.centre_error[i] / e.scene_size);
    }
  }
  WriteTextModel(data.ground_truth, dir.File("gt"));

  const std::string poses = dir.File("out/poses.txt");
  const auto run = testing::RunRgm("localize --workspace_path " + ws + " --image_path " + queries + " --output_path " +
                                   poses + kSmall);
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("zz_blank.png: not posed: "), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("7 of 8 queries posed"), std::string::npos) << run.output;
  EXPECT_EQ(testing::ReadFileText(ws + "/sparse/0/images.bin") + testing::ReadFileText(ws + "/sparse/0/points3D.bin"), model_files)
      << "the model changed";

  // The poses, in the model's frame: compared with the truth after the
  // similarity that takes the model's centres to the true ones.
  const std::vector<ModelImage> posed = ReadPoses(poses);
  ASSERT_EQ(posed.size(), 7u);
  std::map<std::string, const ModelImage*> truth;
  for (const auto& [id, im] : data.ground_truth.images) truth[im.name] = &im;
  std::vector<Eigen::Vector3d> src, dst;
  for (const auto& [id, im] : model.images) {
    src.push_back(im.Center());
    dst.push_back(truth.at(im.name)->Center());
  }
  const Similarity sim = AlignPoints(src, dst);
  const double extent = 2 * 5.0 * std::sin(30 * M_PI / 180);  // the arc's chord
  for (const ModelImage& q : posed) {
    if (q.name == "wide.png" || q.name == "view_05_exif.jpg") continue;  // not in the truth (below)
    ASSERT_TRUE(truth.count(q.name)) << q.name;
    const ModelImage& t = *truth.at(q.name);
    const double rotation = RotationAngleDeg(q.R() * sim.R.transpose() * t.R().transpose());
    const double centre = (sim.Apply(q.Center()) - t.Center()).norm() / extent;
    std::printf("%s: %.3f degrees, %.3f %% of the arc\n", q.name.c_str(), rotation, 100 * centre);
    EXPECT_LT(rotation, 1.0) << q.name;  // measured 0.33-0.42 (the alignment from centres alone included)
    EXPECT_LT(centre, 0.01) << q.name;
  }
  const JsonValue report = ParseJson(testing::ReadFileText(dir.File("out/poses.json")), "poses.json");
  EXPECT_EQ(report.Number("posed"), 7);
  const JsonValue* per_query = report.Find("per_query");
  ASSERT_NE(per_query, nullptr);
  const JsonValue* first = per_query->Find(data.names[1]);
  ASSERT_NE(first, nullptr);
  EXPECT_GT(first->Number("inliers"), 100);
  // Each query's focal length estimated; the queries of the model's camera
  // then take that camera, whose own estimate agrees; the wider lens keeps
  // its own.
  const double model_focal = model.cameras.begin()->second.MeanFocalLength();
  EXPECT_FALSE(first->Find("focal_estimated")->boolean);
  EXPECT_NEAR(first->Number("focal_length"), model_focal, 0.01);
  EXPECT_NE(run.output.find(data.names[1] + ": posed"), std::string::npos);
  EXPECT_NE(run.output.find("its own estimate"), std::string::npos) << run.output;
  const JsonValue* wide = per_query->Find("wide.png");
  ASSERT_NE(wide, nullptr);
  EXPECT_TRUE(wide->Find("posed")->boolean);
  EXPECT_TRUE(wide->Find("focal_estimated")->boolean);
  std::printf("focal lengths: model %.1f px (true %.1f), wide query %.1f px (true %.1f)\n", model_focal, 0.9 * 320,
              wide->Number("focal_length"), 0.7 * 320);
  EXPECT_NEAR(wide->Number("focal_length"), 0.7 * 320, 0.03 * 0.7 * 320);
  // The EXIF focal length agrees with the model camera's: that camera taken.
  EXPECT_NE(run.output.find("its EXIF focal length, 292.6 px, agreed"), std::string::npos) << run.output;
  EXPECT_NEAR(per_query->Find("view_05_exif.jpg")->Number("focal_length"), model_focal, 0.01);
  EXPECT_NE(per_query->Find("zz_blank.png")->String("why"), "");

  // With --ImageReader.mask_path every query needs its mask: one missing is
  // named before any query is matched.
  fs::create_directories(dir.File("no_masks"));
  const auto unmasked = testing::RunRgm("localize --workspace_path " + ws + " --image_path " + queries +
                                        " --output_path " + dir.File("masked.txt") + " --ImageReader.mask_path " +
                                        dir.File("no_masks") + kSmall);
  EXPECT_NE(unmasked.exit_code, 0);
  EXPECT_NE(unmasked.output.find(dir.File("no_masks") + "/" + data.names[1] + ".png"), std::string::npos)
      << unmasked.output;
  EXPECT_EQ(unmasked.output.find("localizing ["), std::string::npos) << unmasked.output;

  // Masks given: a query with its left half masked is posed from fewer correspondences.
  fs::create_directories(dir.File("masks"));
  for (const std::string& name : ListImages(queries)) {
    const cv::Size size = ReadImageSize(queries + "/" + name);
    cv::Mat m(size, CV_8U, cv::Scalar(255));
    if (name == data.names[5]) m(cv::Rect(0, 0, size.width / 2, size.height)).setTo(0);
    ASSERT_TRUE(cv::imwrite(dir.File("masks/" + name + ".png"), m));
  }
  const auto masked = testing::RunRgm("localize --workspace_path " + ws + " --image_path " + queries +
                                      " --output_path " + dir.File("masked.txt") + " --ImageReader.mask_path " +
                                      dir.File("masks") + kSmall);
  ASSERT_EQ(masked.exit_code, 0) << masked.output;
  const JsonValue masked_report = ParseJson(testing::ReadFileText(dir.File("masked.json")), "masked.json");
  EXPECT_EQ(masked_report.Number("posed"), 7);
  const double all_half = per_query->Find(data.names[5])->Number("correspondences");
  const double one_half = masked_report.Find("per_query")->Find(data.names[5])->Number("correspondences");
  std::printf("%s: %.0f correspondences, %.0f with its left half masked\n", data.names[5].c_str(), all_half, one_half);
  EXPECT_LT(one_half, 0.75 * all_half);
  EXPECT_GT(one_half, 0.1 * all_half);

  // rgm eval localize reads the same files.
  const auto eval = testing::RunRgm("eval localize --poses " + poses + " --model_path " + ws + "/sparse/0 --gt_path " +
                                    dir.File("gt") + " --image_path " + queries + " --report_path " + dir.File("eval.json"));
  ASSERT_EQ(eval.exit_code, 0) << eval.output;
  const JsonValue e = ParseJson(testing::ReadFileText(dir.File("eval.json")), "eval.json");
  EXPECT_EQ(e.Number("posed"), 7);
  EXPECT_EQ(e.Number("pairs"), 30);  // 5 queries in the truth x 6 model images
  EXPECT_GT(e.Number("auc5"), 85);
}

TEST(Masks, AMaskedHalfGetsNoKeypointAndTheSceneStillRegisters) {
  testing::TempDir dir;
  const std::string images = dir.File("images"), masks = dir.File("masks");
  const testing::SyntheticDataset data =
      testing::RenderDataset(TestScene(11), ArcCameras(7, 320, 240, 5.0, 60.0, 1.0), images);
  fs::create_directories(masks);
  const std::string masked = data.names[3];
  for (const std::string& name : data.names) {
    cv::Mat m(240, 320, CV_8U, cv::Scalar(255));
    if (name == masked) m(cv::Rect(0, 0, 160, 240)).setTo(0);
    ASSERT_TRUE(cv::imwrite(masks + "/" + name + ".png", m));
  }
  const std::string args = "reconstruct --image_path " + images + " --workspace_path " + dir.File("ws") +
                           " --ImageReader.single_camera 1 --ImageReader.mask_path " + masks + kSmall;
  const auto run = testing::RunRgm(args);
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_EQ(ReadModel(dir.File("ws/sparse/0")).images.size(), 7u);
  const auto keypoints = KeypointsByName(dir.File("ws/database.db"));
  ASSERT_TRUE(keypoints.count(masked));
  EXPECT_GT(keypoints.at(masked).size(), 100u);
  for (const auto& k : keypoints.at(masked)) ASSERT_GE(k[0], 160.0f) << "a keypoint on the masked half";
  int left = 0;
  for (const auto& k : keypoints.at(data.names[2])) left += k[0] < 160.0f;
  EXPECT_GT(left, 50) << "the unmasked image lost its left half too";

  // A changed mask re-matches that image's pairs; a missing one is an error
  // naming the file before any matching, and the database loses nothing.
  const std::string before = testing::DumpDatabase(dir.File("ws/database.db"));
  fs::remove(masks + "/" + data.names[5] + ".png");
  const auto missing = testing::RunRgm(args);
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find(masks + "/" + data.names[5] + ".png"), std::string::npos) << missing.output;
  EXPECT_EQ(missing.output.find("matching ["), std::string::npos) << missing.output;
  EXPECT_EQ(testing::DumpDatabase(dir.File("ws/database.db")), before);
  ASSERT_TRUE(cv::imwrite(masks + "/" + data.names[5] + ".png", cv::Mat(100, 100, CV_8U, cv::Scalar(255))));
  const auto wrong = testing::RunRgm(args);
  EXPECT_NE(wrong.exit_code, 0);
  EXPECT_NE(wrong.output.find("100x100"), std::string::npos) << wrong.output;
  ASSERT_TRUE(cv::imwrite(masks + "/" + data.names[5] + ".png", cv::Mat(240, 320, CV_8U, cv::Scalar(255))));
  // The same mask content rewritten (PNG bytes identical): nothing to match again.
  const auto same = testing::RunRgm(args);
  ASSERT_EQ(same.exit_code, 0) << same.output;
}

}  // namespace
}  // namespace rgm
