// The global path on a rendered street of facades (synth/street.h).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <map>

#include "global/global_mapper.h"
#include "pipeline/stages.h"
#include "sfm/metrics.h"
#include "synth/street.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

constexpr int kViews = 16;

// COLMAP's camera per image (no EXIF, so every camera starts at 1.2 x the
// image's width and has no prior): the view graph's pairs barely pin a single
// image's focal length, and each one's own drifts in the adjustments (a
// rendered 24-view street: 383-1049 px against the true 819, the model 7 deg
// off). Cameras alike are calibrated and adjusted as one.
TEST(Street, OneCameraPerImageOfOneBodyIsCalibratedAsOne) {
  testing::TempDir dir;
  const std::string images = dir.File("images");
  const std::vector<PinholeCamera> cams = StreetCameras(kViews, 320, 240);
  const testing::SyntheticDataset data =
      testing::RenderDataset(StreetScene(kStreetStep * ((kViews + 1) / 2), 5), cams, images);
  const std::string database = dir.File("database.db");
  {
    Database db(database);
    ASSERT_EQ(ImportImages(db, images, ImageReaderOptions()).images_added, kViews);
    ASSERT_EQ(db.ReadAllCameras().size(), static_cast<size_t>(kViews));
    testing::GroundTruthMatcher matcher(&data);
    MatchStageOptions match;
    match.sampling.num_matches = 3000;
    RunMatchStage(db, images, matcher, match);
    RunVerifyStage(db, VerifyStageOptions());
  }
  std::map<bool, double> median;
  for (const bool share : {true, false}) {
    GlobalMapperOptions options;
    options.view_graph.share_alike_cameras = share;
    const std::string out = dir.File(share ? "shared" : "alone");
    const GlobalMapperResult r = RunGlobalMapper(database, images, out, options, nullptr);
    const AbsoluteErrors e = CompareToGroundTruth(r.initial, data.ground_truth);
    ASSERT_EQ(e.registered, kViews);
    std::vector<double> f;
    for (const auto& [id, c] : r.initial.cameras) f.push_back(c.MeanFocalLength());
    ASSERT_EQ(f.size(), static_cast<size_t>(kViews));
    median[share] = Median(e.rotation_deg);
    std::printf("%s: rotation median %.3f deg (at most %.3f), focal lengths %.1f-%.1f px (true %.1f)\n",
                share ? "alike cameras as one" : "each camera alone", median[share],
                *std::max_element(e.rotation_deg.begin(), e.rotation_deg.end()),
                *std::min_element(f.begin(), f.end()), *std::max_element(f.begin(), f.end()), cams[0].fx);
    if (!share) continue;
    for (const double v : f) {
      EXPECT_DOUBLE_EQ(v, f[0]);
      EXPECT_NEAR(v, cams[0].fx, 0.02 * cams[0].fx);
    }
  }
  EXPECT_LT(median[true], 0.3);
  EXPECT_LT(median[true], 0.7 * median[false]) << "the shared calibration should pose the street better";
}

}  // namespace
}  // namespace rgm
