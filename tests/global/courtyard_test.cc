// The global path on a rendered courtyard whose four walls carry one facade
// (synth/courtyard.h), matched by a matcher the facade fools: every pair of
// views about half a turn apart round the loop (5, 6 or 7 of 12 steps) is
// matched as if the far view saw the near view's wall, each point to its
// copy on the opposite wall. Those pairs verify with hundreds of inliers and
// a relative pose 150-180 degrees off, as the held-out courtyards' wrong
// pairs did; the guided rounds then spread such matches to more pairs
// through third images. The other pairs get their true matches.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdio>
#include <set>

#include "global/global_mapper.h"
#include "pipeline/stages.h"
#include "sfm/metrics.h"
#include "synth/courtyard.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

constexpr int kViews = 12;  // 30 degree steps

class FacadeConfusedMatcher : public testing::GroundTruthMatcher {
 public:
  FacadeConfusedMatcher(const testing::SyntheticDataset* data, std::set<std::pair<int, int>>* confused)
      : GroundTruthMatcher(data), data_(data), confused_(confused) {}

  DenseMatch Match(const ImageView& a, const ImageView& b) override {
    const int i = Index(a.name), j = Index(b.name);
    const int steps = ((j - i) % kViews + kViews) % kViews;  // how far round the loop j is from i
    if (std::abs(steps - kViews / 2) > 1) return GroundTruthMatcher::Match(a, b);
    confused_->insert({std::min(i, j), std::max(i, j)});
    // View j taken for the view of the opposite wall, half a turn on: it
    // projects X where j projects the turned point, and sees the same facade.
    PinholeCamera as_seen = data_->cameras[j];
    as_seen.R = as_seen.R * CourtyardHalfTurn().transpose();
    const cv::Mat depth_seen = Render(data_->scene, as_seen, false).depth;
    const PinholeCamera& ci = data_->cameras[i];
    cv::Mat front_ab, front_ba;
    DenseMatch m;
    m.flow_ab = FlowFromDepth(data_->depths[i], ci, as_seen, &front_ab);
    m.flow_ba = FlowFromDepth(depth_seen, as_seen, ci, &front_ba);
    cv::Mat valid_ab = ForwardBackwardValid(m.flow_ab, m.flow_ba) & front_ab;
    cv::Mat valid_ba = ForwardBackwardValid(m.flow_ba, m.flow_ab) & front_ba;
    valid_ab.convertTo(m.certainty_ab, CV_32F);
    valid_ba.convertTo(m.certainty_ba, CV_32F);
    return m;
  }

 private:
  int Index(const std::string& name) const {
    for (size_t k = 0; k < data_->names.size(); ++k) {
      if (data_->names[k] == name) return static_cast<int>(k);
    }
    throw std::runtime_error("unknown image " + name);
  }
  const testing::SyntheticDataset* data_;
  std::set<std::pair<int, int>>* confused_;
};

TEST(Courtyard, GlobalPathPosesEveryViewDespiteTheRepeatedFacade) {
  testing::TempDir dir;
  const std::string images = dir.File("images");
  const testing::SyntheticDataset data =
      testing::RenderDataset(CourtyardScene(3), CourtyardCameras(kViews, 320, 240, 3), images);
  const std::string database = dir.File("database.db");
  {
    Database db(database);
    ImageReaderOptions reader;
    reader.single_camera = true;
    ASSERT_EQ(ImportImages(db, images, reader).images_added, kViews);
    std::set<std::pair<int, int>> confused;
    FacadeConfusedMatcher matcher(&data, &confused);
    MatchStageOptions match;
    match.sampling.num_matches = 3000;
    RunMatchStage(db, images, matcher, match);
    EXPECT_EQ(confused.size(), 18u);  // each view with the three 5, 6 and 7 steps on: 12 x 3 / 2 pairs
    RunVerifyStage(db, VerifyStageOptions());
  }
  ColmapOptions colmap;
  colmap.log_path = dir.File("colmap.log");
  GlobalMapperOptions options;
  options.ground_truth_path = dir.File("gt");
  WriteTextModel(data.ground_truth, options.ground_truth_path);
  const GlobalMapperResult r = RunGlobalMapper(database, images, dir.File("global"), options, &colmap);
  // The step-by-step figures: the wrong pairs reach the view graph, and are gone after rotation averaging.
  ASSERT_GE(r.ground_truth.size(), 5u);
  EXPECT_GT(r.ground_truth[0].edges_over_10deg, 0) << "the facade must fool the matcher, or this tests nothing";
  // Measured: every view within 0.26 deg and 0.27 % of the scene (median 0.08 deg, 0.12 %).
  const AbsoluteErrors initial = CompareToGroundTruth(r.initial, data.ground_truth);
  const AbsoluteErrors final_ = CompareToGroundTruth(ReadModel(dir.File("global") + "/sparse/0"), data.ground_truth);
  std::printf("initial poses: %d of %d, rotation median %.3f deg, centre median %.3f %%; final: %d, %.3f deg (at most "
              "%.3f), %.3f %% (at most %.3f %%)\n",
              initial.registered, kViews, Median(initial.rotation_deg), 100 * Median(initial.centre_error) / initial.scene_size,
              final_.registered, Median(final_.rotation_deg),
              *std::max_element(final_.rotation_deg.begin(), final_.rotation_deg.end()),
              100 * Median(final_.centre_error) / final_.scene_size,
              100 * *std::max_element(final_.centre_error.begin(), final_.centre_error.end()) / final_.scene_size);
  ASSERT_EQ(final_.registered, kViews);
  // The final model's binary files are rgm's own: colmap must read them.
  RunColmap(colmap, "model_analyzer", {"--path", dir.File("global") + "/sparse/0"});
  for (size_t k = 0; k < final_.rotation_deg.size(); ++k) {
    EXPECT_LT(final_.rotation_deg[k], 0.5) << final_.names[k];
    EXPECT_LT(final_.centre_error[k], 0.006 * final_.scene_size) << final_.names[k];
  }
}

}  // namespace
}  // namespace rgm
