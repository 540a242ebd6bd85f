#include "matcher/keypoint_adjustment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <set>
#include <ATen/Parallel.h>

#include "matcher/anchors.h"
#include "matcher/guided.h"
#include "matcher/keypoint_adjustment.h"
#include "sfm/keypoint_merging.h"
#include "tests/support/test_scene.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"
#include "util/image_io.h"
#include "tests/support/texture.h"

namespace rgm {
namespace {

using testing::GridPoints;
using testing::Texture;

TEST(KeypointAdjustment, TracksWithAConflictingMatchAreStillAdjusted) {
  const Texture texture(11);
  const int w = 200, h = 160;
  const std::array<cv::Point2d, 3> shift = {cv::Point2d(0, 0), cv::Point2d(5, 3), cv::Point2d(-4, 6)};
  std::vector<std::shared_ptr<const RefinementImage>> images;
  for (const auto& d : shift) {
    images.push_back(std::make_shared<const RefinementImage>(
        texture.Render(w, h, [&](const cv::Point2d& p) { return p + d; }), 1));
  }
  // Texture point s is at s - shift[k] in image k (original pixels); the
  // keypoints of images 1 and 2 sit off it by a detector's error, image 0
  // has a second corner 3 px from each point.
  const std::vector<cv::Point2f> points = GridPoints(w, h, 30, 12);
  const std::array<cv::Point2d, 3> error = {cv::Point2d(0, 0), cv::Point2d(1.2, 0.3), cv::Point2d(-0.3, -0.5)};
  std::vector<AnchorPoints> keypoints(3);
  for (int k = 0; k < 3; ++k) {
    for (const auto& s : points) {
      const cv::Point2d q = cv::Point2d(s) - shift[k] + error[k];
      keypoints[k].push_back({ToColmapPixel(static_cast<float>(q.x)), ToColmapPixel(static_cast<float>(q.y))});
    }
  }
  const uint32_t n = static_cast<uint32_t>(points.size());
  for (uint32_t i = 0; i < n; ++i) keypoints[0].push_back({keypoints[0][i][0] + 3, keypoints[0][i][1]});
  std::vector<KeypointPairMatches> pairs = {{0, 1, {}}, {0, 2, {}}, {1, 2, {}}};
  for (uint32_t i = 0; i < n; ++i) {
    for (auto& p : pairs) p.matches.push_back({i, i});
    pairs[0].matches.push_back({n + i, i});  // image 0's second corner, also matched to image 1's keypoint
  }
  const auto spread = [&](const std::vector<AnchorPoints>& kp) {  // mean distance of a track's points, texture px
    double sum = 0;
    for (uint32_t i = 0; i < n; ++i) {
      const auto at = [&](int k) {
        return cv::Point2d(FromColmapPixel(kp[k][i][0]), FromColmapPixel(kp[k][i][1])) + shift[k];
      };
      sum += cv::norm(at(1) - at(0)) + cv::norm(at(2) - at(0)) + cv::norm(at(2) - at(1));
    }
    return sum / (3 * n);
  };
  std::vector<AnchorPoints> adjusted = keypoints;
  const KeypointAdjustmentStats stats = AdjustKeypoints(
      pairs, [&](int i) { return images[i]; }, RefinementOptions(), KeypointAdjustmentOptions(), &adjusted);
  EXPECT_EQ(stats.tracks, static_cast<int64_t>(n));  // one per point; the second corners join none
  EXPECT_EQ(stats.observations, static_cast<int64_t>(2 * n));
  EXPECT_GT(stats.moved, static_cast<int64_t>(2 * n * 9 / 10));
  const double before = spread(keypoints), after = spread(adjusted);
  std::printf("conflicting tracks: %lld of %lld observations moved; spread %.3f -> %.3f px\n",
              static_cast<long long>(stats.moved), static_cast<long long>(stats.observations), before, after);
  EXPECT_GT(before, 1.0);
  EXPECT_LT(after, 0.1);
  for (uint32_t i = n; i < 2 * n; ++i) EXPECT_EQ(adjusted[0][i], keypoints[0][i]);  // left where detected
}

// After adjustment, a match whose second keypoint is a neighbouring corner
// (2.5 px off the point, where adjustment could not move it) is dropped by
// the re-check; the matches on their point stay.
TEST(KeypointAdjustment, ReCheckDropsMatchesToANeighbouringCorner) {
  const Texture texture(12);
  const int w = 200, h = 160;
  const cv::Point2d shift(6, -4);
  const auto a = std::make_shared<const RefinementImage>(texture.Render(w, h, [](const cv::Point2d& p) { return p; }), 1);
  const auto b = std::make_shared<const RefinementImage>(
      texture.Render(w, h, [&](const cv::Point2d& p) { return p + shift; }), 1);
  const std::vector<cv::Point2f> points = GridPoints(w, h, 30, 10);
  std::vector<AnchorPoints> keypoints(2);
  KeypointPairMatches pair{0, 1, {}};
  std::vector<bool> off;
  for (size_t i = 0; i < points.size(); ++i) {
    const bool wrong = i % 5 == 0;
    const cv::Point2d q = cv::Point2d(points[i]) - shift + (wrong ? cv::Point2d(2.0, 1.5) : cv::Point2d(0.1, -0.1));
    keypoints[0].push_back({ToColmapPixel(points[i].x), ToColmapPixel(points[i].y)});
    keypoints[1].push_back({ToColmapPixel(static_cast<float>(q.x)), ToColmapPixel(static_cast<float>(q.y))});
    pair.matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(i)});
    off.push_back(wrong);
  }
  std::vector<KeypointPairMatches> pairs = {pair};
  KeypointAdjustmentOptions options;
  options.max_match_error = 1.0;
  const std::vector<std::shared_ptr<const RefinementImage>> images = {a, b};
  const int64_t dropped = DropInconsistentMatches(&pairs, [&](int i) { return images[i]; }, RefinementOptions(),
                                                  options, keypoints);
  const int64_t wrong = std::count(off.begin(), off.end(), true);
  EXPECT_EQ(dropped, wrong);
  ASSERT_EQ(pairs[0].matches.size(), points.size() - static_cast<size_t>(wrong));
  for (const auto& m : pairs[0].matches) EXPECT_FALSE(off[m[0]]) << "match " << m[0] << " is 2.5 px off";
}

// Chains through third images propose what a pair's own matches miss, in
// whichever order the pairs are stored; a pair's own matches are not
// proposed again.

}  // namespace
}  // namespace rgm
