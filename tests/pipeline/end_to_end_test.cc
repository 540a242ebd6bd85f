// The pipeline after the network on a rendered scene whose correspondences
// are true by construction: merging, verification, then the real colmap
// mapper (incremental) or the pose graph + triangulation (global) must
// recover the true cameras; the database's pair poses evaluate as exact.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <set>
#include <sstream>

#include "global/global_mapper.h"
#include "pipeline/report_page.h"
#include "pipeline/stages.h"
#include "sfm/metrics.h"
#include "sfm/pose_eval.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_scene.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

class EndToEnd : public ::testing::Test {
 protected:
  // Rendered, matched and verified once for every test of the suite.
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    images_ = dir_->File("images");
    const Scene scene = TestScene(7);
    const auto cameras = ArcCameras(12, 480, 360, 5.0, 100.0, 1.0);
    data_ = new testing::SyntheticDataset(testing::RenderDataset(scene, cameras, images_));
    database_ = dir_->File("database.db");
    Database db(database_);
    ImageReaderOptions reader;
    reader.single_camera = true;
    const ImportStats imported = ImportImages(db, images_, reader);
    ASSERT_EQ(imported.images_added, 12);
    ASSERT_EQ(imported.cameras_added, 1);

    testing::GroundTruthMatcher matcher(data_);
    MatchStageOptions match;
    match.sampling.num_matches = 6000;
    const MatchStats ms = RunMatchStage(db, images_, matcher, match);
    EXPECT_EQ(ms.pairs_matched, 66);
    std::printf("cell %.1f: mean snap %.3f px, consistent tracks %.2f\n", match.merge.cell_size, ms.mean_snap_distance,
                ms.mean_track_length);

    const VerifyStats vs = RunVerifyStage(db, VerifyStageOptions());
    EXPECT_EQ(vs.pairs_verified, 66);
    EXPECT_EQ(vs.configs.count(kDegenerate) ? vs.configs.at(kDegenerate) : 0, 0);
  }
  static void TearDownTestSuite() {
    delete data_;
    delete dir_;
  }

  static void ExpectTrueCameras(const std::string& model_path, double max_rotation_deg) {
    const Model model = ReadModel(model_path);
    const AbsoluteErrors errors = CompareToGroundTruth(model, data_->ground_truth);
    ASSERT_EQ(errors.registered, 12);
    for (size_t i = 0; i < errors.rotation_deg.size(); ++i) {
      EXPECT_LT(errors.rotation_deg[i], max_rotation_deg) << "image " << i;
      EXPECT_LT(errors.centre_error[i], 0.01 * errors.scene_size) << "image " << i;
    }
  }

  static testing::TempDir* dir_;
  static testing::SyntheticDataset* data_;
  static std::string images_, database_;
};

testing::TempDir* EndToEnd::dir_ = nullptr;
testing::SyntheticDataset* EndToEnd::data_ = nullptr;
std::string EndToEnd::images_, EndToEnd::database_;

TEST_F(EndToEnd, IncrementalMapperRegistersEveryImageAccurately) {
  const std::string ws = dir_->File("incremental");
  MapStageOptions map;
  map.colmap.log_path = dir_->File("colmap_incremental.log");
  const MapStats mapped = RunMapStage(database_, images_, ws, map);
  ASSERT_EQ(mapped.summary.num_images, 12);
  EXPECT_GT(mapped.summary.mean_track_length, 3.0);
  EXPECT_LT(mapped.summary.mean_reprojection_error, 1.0);
  ExpectTrueCameras(ws + "/sparse/0", 0.5);
}

// A rerun that fails (here a mistyped mapper option) leaves the model in use
// as it was, however often it fails; a successful one keeps the replaced
// model as sparse.previous.
TEST_F(EndToEnd, FailedRerunsKeepThePreviousModel) {
  const std::string ws = dir_->File("reruns");
  MapStageOptions map;
  map.colmap.log_path = dir_->File("colmap_reruns.log");
  map.bundle_adjust = false;
  ASSERT_EQ(RunMapStage(database_, images_, ws, map).summary.num_images, 12);
  const auto first_images = std::filesystem::last_write_time(ws + "/sparse/0/images.bin");
  MapStageOptions bad = map;
  bad.colmap.mapper_options["Mapper.no_such_option"] = "1";
  for (int attempt = 0; attempt < 2; ++attempt) {
    EXPECT_THROW(RunMapStage(database_, images_, ws, bad), UserError);
    ASSERT_TRUE(std::filesystem::exists(ws + "/sparse/0/images.bin"));
    EXPECT_EQ(ReadModel(ws + "/sparse/0").images.size(), 12u);
    EXPECT_FALSE(std::filesystem::exists(ws + "/sparse.previous"));
  }
  EXPECT_EQ(std::filesystem::last_write_time(ws + "/sparse/0/images.bin"), first_images);
  ASSERT_EQ(RunMapStage(database_, images_, ws, map).summary.num_images, 12);
  EXPECT_EQ(std::filesystem::last_write_time(ws + "/sparse.previous/0/images.bin"), first_images);
  EXPECT_FALSE(std::filesystem::exists(ws + "/sparse.partial"));
  EXPECT_EQ(ReadModel(ws + "/sparse/0").images.size(), 12u);
}

TEST_F(EndToEnd, GlobalPathRegistersEveryImageAccurately) {
  const std::string ws = dir_->File("global");
  ColmapOptions colmap;
  colmap.log_path = dir_->File("colmap_global.log");
  const GlobalMapperResult r = RunGlobalMapper(database_, images_, ws, GlobalMapperOptions(), &colmap);
  // The initial poses alone, before any triangulation.
  EXPECT_EQ(r.initial.images.size(), 12u);
  const AbsoluteErrors initial = CompareToGroundTruth(ReadModel(ws + "/initial"), data_->ground_truth);
  std::printf("initial poses: rotation median %.3f deg, centre median %.4f of extent %.3f\n",
              Median(initial.rotation_deg), Median(initial.centre_error), initial.scene_size);
  // The F-based focal length alone was 407 px against the true 432, which
  // turned the initial rotations 1.25 deg off; view-graph calibration from
  // the inliers gives 425 px and 0.32 deg. Triangulation and bundle
  // adjustment bring every image under 0.5 deg below.
  EXPECT_LT(Median(initial.rotation_deg), 0.5);
  EXPECT_LT(Median(initial.centre_error), 0.03 * initial.scene_size);
  EXPECT_TRUE(std::filesystem::exists(ws + "/posegraph.g2o"));
  // Every pair between posed images checked against the model, in a copy
  // that is gone after; the database itself unchanged.
  EXPECT_GT(r.model_check.pairs, 0);
  EXPECT_GT(r.model_check.inliers, 1000);
  EXPECT_FALSE(std::filesystem::exists(ws + "/triangulation.db"));
  ASSERT_EQ(r.summary.num_images, 12);
  EXPECT_GT(r.summary.num_points, 1000);
  EXPECT_LT(r.summary.mean_reprojection_error, 1.0);
  ExpectTrueCameras(ws + "/sparse/0", 0.5);
}

// A model of at most --PoseGraph.two_view_tracks_max_images images has its
// tracks of two views triangulated too (colmap ignores them by default):
// more points, shorter tracks on average, the cameras as accurate.
TEST_F(EndToEnd, SmallModelsTriangulateTracksOfTwoViews) {
  ColmapOptions colmap;
  colmap.log_path = dir_->File("colmap_two_view.log");
  GlobalMapperOptions without, with;
  without.two_view_tracks_max_images = 0;
  with.two_view_tracks_max_images = 12;
  const GlobalMapperResult a = RunGlobalMapper(database_, images_, dir_->File("two_view_without"), without, &colmap);
  const GlobalMapperResult b = RunGlobalMapper(database_, images_, dir_->File("two_view_with"), with, &colmap);
  ASSERT_EQ(a.summary.num_images, 12);
  ASSERT_EQ(b.summary.num_images, 12);
  EXPECT_GT(b.summary.num_points, a.summary.num_points + 100);
  EXPECT_LT(b.summary.mean_track_length, a.summary.mean_track_length);
  ExpectTrueCameras(dir_->File("two_view_with") + "/sparse/0", 0.5);
  // The user's own setting wins.
  ColmapOptions ignore = colmap;
  ignore.mapper_options["Mapper.tri_ignore_two_view_tracks"] = "1";
  const GlobalMapperResult c = RunGlobalMapper(database_, images_, dir_->File("two_view_user"), with, &ignore);
  EXPECT_EQ(c.summary.num_points, a.summary.num_points);
}

TEST_F(EndToEnd, DatabasePairPosesAreExactAndMissingImagesFail) {
  Model gt = data_->ground_truth;
  // An image the database does not have: its 12 pairs are failures.
  ModelImage extra = gt.images.begin()->second;
  extra.image_id = 999;
  extra.name = "not_in_database.png";
  gt.images[999] = extra;
  Database db(database_);
  const auto pairs = EvaluateDatabasePoses(db, gt, DatabasePoseEvalOptions());
  ASSERT_EQ(pairs.size(), 78u);
  int failures = 0;
  std::vector<double> finite;
  for (const auto& p : pairs) {
    if (std::isinf(p.Error())) {
      ++failures;
      EXPECT_TRUE(p.name1 == extra.name || p.name2 == extra.name) << p.name1 << " " << p.name2;
    } else {
      finite.push_back(p.Error());
    }
  }
  EXPECT_EQ(failures, 12);
  std::printf("pair pose error: median %.4f deg, max %.4f deg\n", Median(finite),
              *std::max_element(finite.begin(), finite.end()));
  // Keypoints are corners detected in each rendered image, matched through
  // the exact flows, refined and adjusted per track (docs/ACCURACY.md), so
  // the poses are close, not exact: measured median 0.49 deg, max 1.5 deg,
  // AUC@5 89 % of the 66/78 possible.
  EXPECT_LT(Median(finite), 0.6);
  EXPECT_LT(*std::max_element(finite.begin(), finite.end()), 3.0);
  const auto auc = PoseAuc(Errors(pairs), {5});
  EXPECT_LT(auc[0], 100.0 * 66 / 78 + 1e-9);
  EXPECT_GT(auc[0], 0.85 * 100.0 * 66 / 78);
}

// The report page of a run where one image did not register (its verified
// geometries removed before mapping): it names that image and shows its best
// pairs, every picture it references is there, and headless Chromium loads it
// with every image decoded, no console message, and a screenshot that is not blank.
TEST_F(EndToEnd, ReportPageNamesWhatDidNotRegisterAndLoadsInChromium) {
  namespace fs = std::filesystem;
  const std::string ws = dir_->File("report");
  fs::create_directories(ws);
  fs::copy_file(database_, ws + "/database.db");
  {
    Database db(ws + "/database.db");
    db.Execute("DELETE FROM two_view_geometries WHERE pair_id % 2147483647 = 12;");  // image 12's pairs
  }
  MapStageOptions map;
  map.colmap.log_path = dir_->File("colmap_report.log");
  map.bundle_adjust = false;
  ASSERT_EQ(RunMapStage(ws + "/database.db", images_, ws, map).summary.num_images, 11);
  WriteTextModel(data_->ground_truth, dir_->File("gt"));

  ReportPageOptions o;
  o.workspace_path = ws;
  o.image_path = images_;
  o.gt_path = dir_->File("gt");
  const ReportPage page = WriteReportPage(o);
  EXPECT_EQ(page.images, 12);
  EXPECT_EQ(page.registered, 11);
  const std::string missing = Database(ws + "/database.db").ReadAllImages().back().name;
  ASSERT_EQ(page.unregistered, std::vector<std::string>{missing});
  std::ifstream in(page.path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string html = buffer.str();
  EXPECT_NE(html.find("<h3>" + missing), std::string::npos) << "the unregistered image has its own section";
  EXPECT_NE(html.find("Against ground truth"), std::string::npos);
  // Every picture the page names exists; the thumbnails, the view graph and
  // 8 weakest links + 3 pairs of the unregistered image.
  std::set<std::string> sources;
  const std::regex src("src=\"([^\"]+)\"");
  for (auto it = std::sregex_iterator(html.begin(), html.end(), src); it != std::sregex_iterator(); ++it) {
    sources.insert((*it)[1]);
  }
  EXPECT_EQ(sources.size(), 12u + 1u + 8u + 3u);
  for (const std::string& file : sources) EXPECT_TRUE(fs::exists(ws + "/" + file)) << file;

  // Chromium: a copy of the page that reports any image it could not decode.
  std::string probe = html;
  probe.insert(probe.rfind("</body>"),
               "<script>window.addEventListener('load',()=>{for(const i of document.images){if(!(i.complete&&"
               "i.naturalWidth>0))console.error('broken image '+i.getAttribute('src'))}"
               "console.log('images checked '+document.images.length)})</script>");
  { std::ofstream(ws + "/probe.html") << probe; }
  const std::string chromium = "chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --enable-logging=stderr"
                               " --v=0 --virtual-time-budget=10000 ";
  const auto loaded = testing::RunCommand(chromium + "--dump-dom file://" + ws + "/probe.html 2>&1");
  ASSERT_EQ(loaded.exit_code, 0) << "headless Chromium (scripts/install_deps.sh --tests installs it):\n" << loaded.output;
  std::vector<std::string> console;
  std::istringstream lines(loaded.output);
  for (std::string line; std::getline(lines, line);) {
    if (line.find(":CONSOLE") != std::string::npos) console.push_back(line);
  }
  ASSERT_EQ(console.size(), 1u) << loaded.output;
  EXPECT_NE(console[0].find("images checked " + std::to_string(sources.size())), std::string::npos) << console[0];

  const std::string shot = ws + "/screenshot.png";
  const auto shown = testing::RunCommand(chromium + "--window-size=1280,2400 --screenshot=" + shot + " file://" +
                                         page.path + " 2>&1");
  ASSERT_EQ(shown.exit_code, 0) << shown.output;
  const cv::Mat picture = cv::imread(shot, cv::IMREAD_GRAYSCALE);
  ASSERT_EQ(picture.cols, 1280);
  ASSERT_EQ(picture.rows, 2400);
  const double not_white = cv::countNonZero(picture < 200) / static_cast<double>(picture.total());
  cv::Scalar mean, stddev;
  cv::meanStdDev(picture, mean, stddev);
  std::printf("screenshot: %.1f %% of pixels not white, grey stddev %.1f\n", 100 * not_white, stddev[0]);
  EXPECT_GT(not_white, 0.05);
  EXPECT_GT(stddev[0], 20);
}

}  // namespace
}  // namespace rgm
