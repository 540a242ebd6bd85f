#include "matcher/anchors.h"

#include <gtest/gtest.h>

#include <array>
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

TEST(Anchors, OneKeypointPerPhysicalPointAcrossThreeViews) {
  AnchorOptions anchor_options;
  anchor_options.min_certainty = 0.5;  // callers resolve -1 (the matcher's threshold) first
  testing::TempDir dir;
  const auto cameras = ArcCameras(3, 480, 360, 5.0, 20.0, 1.0);
  const testing::SyntheticDataset data = testing::RenderDataset(TestScene(7), cameras, dir.File("images"));
  testing::GroundTruthMatcher matcher(&data);
  std::vector<RefinementImage> images;
  std::vector<AnchorPoints> anchors;
  for (const std::string& name : data.names) {
    images.emplace_back(ReadImage(dir.File("images/" + name)), 2);
    anchors.push_back(DetectAnchors(images.back(), anchor_options));
    EXPECT_GT(anchors.back().size(), 300u);
  }
  std::vector<PairCorrespondences> pairs;
  for (int i = 0; i < 3; ++i) {
    for (int j = i + 1; j < 3; ++j) {
      const DenseMatch dense = matcher.Match({data.names[i], ReadImage(dir.File("images/" + data.names[i]))},
                                             {data.names[j], ReadImage(dir.File("images/" + data.names[j]))});
      AnchorMatchStats stats;
      pairs.push_back({i, j, MatchAnchors(dense, anchors[i], anchors[j], images[i], images[j], anchor_options,
                                          RefinementOptions(), &stats)});
      EXPECT_GT(pairs.back().matches.size(), 100u);
    }
  }
  const MergedMatches merged = MergeCorrespondences(3, pairs, KeypointMergeOptions(), &anchors);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(merged.keypoints[i], anchors[i]) << "anchors are the keypoints";
  // Keypoint of image 0 -> image 1 -> image 2 closes on 0 -> 2.
  std::map<uint32_t, uint32_t> m01, m12, m02;
  for (const auto& m : merged.pairs[0].matches) m01[m[0]] = m[1];
  for (const auto& m : merged.pairs[1].matches) m02[m[0]] = m[1];
  for (const auto& m : merged.pairs[2].matches) m12[m[0]] = m[1];
  int closed = 0, open = 0;
  for (const auto& [k0, k1] : m01) {
    const auto a = m12.find(k1), b = m02.find(k0);
    if (a == m12.end() || b == m02.end()) continue;
    (a->second == b->second ? closed : open)++;
  }
  std::printf("triangles: %d closed, %d open\n", closed, open);
  EXPECT_GT(closed, 100);
  EXPECT_LT(open, closed / 20 + 1);
  // Every closed triangle is a track of length 3 (points seen in two views
  // only make tracks of 2).
  const TrackStats tracks = ComputeTrackStats(merged.keypoints, merged.pairs);
  EXPECT_GT(tracks.mean_length, 2.3);

  // Keypoint adjustment moves the keypoints of every track onto one
  // physical point: the matches then agree with the exact flows better than
  // the corners detected in each image do.
  const auto median_error = [&](const std::vector<AnchorPoints>& keypoints) {
    std::vector<double> errors;
    for (size_t p = 0; p < merged.pairs.size(); ++p) {
      const int i = merged.pairs[p].image1, j = merged.pairs[p].image2;
      const DenseMatch dense = matcher.Match({data.names[i], ReadImage(dir.File("images/" + data.names[i]))},
                                             {data.names[j], ReadImage(dir.File("images/" + data.names[j]))});
      for (const auto& m : merged.pairs[p].matches) {
        const auto& a = keypoints[i][m[0]];
        const auto& b = keypoints[j][m[1]];
        const int x = static_cast<int>(std::lround(a[0] - 0.5f)), y = static_cast<int>(std::lround(a[1] - 0.5f));
        const cv::Vec2f f = dense.flow_ab.at<cv::Vec2f>(y, x);
        // The flow at the nearest pixel, carried to the sub-pixel position (locally constant).
        errors.push_back(std::hypot(a[0] + f[0] - b[0], a[1] + f[1] - b[1]));
      }
    }
    std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
    return errors[errors.size() / 2];
  };
  std::vector<KeypointPairMatches> keypoint_pairs;
  for (const auto& p : merged.pairs) keypoint_pairs.push_back({p.image1, p.image2, p.matches});
  std::vector<AnchorPoints> adjusted = merged.keypoints;
  const KeypointAdjustmentStats adjustment = AdjustKeypoints(
      keypoint_pairs, [&](int i) { return std::make_shared<const RefinementImage>(images[i]); }, RefinementOptions(),
      KeypointAdjustmentOptions(), &adjusted);
  const double before = median_error(merged.keypoints), after = median_error(adjusted);
  std::printf("adjustment: %lld of %lld observations moved; median error to the exact flow %.3f -> %.3f px\n",
              static_cast<long long>(adjustment.moved), static_cast<long long>(adjustment.observations), before, after);
  EXPECT_GT(adjustment.moved, adjustment.observations / 2);
  EXPECT_LT(after, 0.6 * before);
}

// Two rendered views 10 degrees apart, their anchors and their exact dense
// match (the ground truth's).
struct TwoViews {
  TwoViews() {
    anchor_options.min_certainty = 0.5;
    data = testing::RenderDataset(TestScene(7), ArcCameras(2, 480, 360, 5.0, 10.0, 1.0), dir.File("images"));
    pixels_a = ReadImage(dir.File("images/" + data.names[0]));
    pixels_b = ReadImage(dir.File("images/" + data.names[1]));
    a = RefinementImage(pixels_a, 2);
    b = RefinementImage(pixels_b, 2);
    anchors_a = DetectAnchors(a, anchor_options);
    anchors_b = DetectAnchors(b, anchor_options);
    testing::GroundTruthMatcher matcher(&data);
    dense = matcher.Match({data.names[0], pixels_a}, {data.names[1], pixels_b});
  }
  AnchorOptions anchor_options;
  testing::TempDir dir;
  testing::SyntheticDataset data;
  cv::Mat pixels_a, pixels_b;
  RefinementImage a, b;
  AnchorPoints anchors_a, anchors_b;
  DenseMatch dense;
};

// Image B's anchors that A's look-up already reached (its backward check
// refined them back into A) are not looked up again from B.
TEST(Anchors, AnchorsReachedFromTheFirstImageAreNotLookedUpAgain) {
  TwoViews v;
  AnchorMatchStats stats;
  const auto matches =
      MatchAnchors(v.dense, v.anchors_a, v.anchors_b, v.a, v.b, v.anchor_options, RefinementOptions(), &stats);
  ASSERT_GT(matches.size(), 300u);
  // Each match's anchor of B reached from A costs no second look-up: both
  // directions looked up in full would be about twice the matches more.
  const size_t total = v.anchors_a.size() + v.anchors_b.size();
  std::printf("looked up %ld of %zu anchors, %zu matches\n", static_cast<long>(stats.looked_up), total, matches.size());
  EXPECT_LE(stats.looked_up + static_cast<int64_t>(matches.size()) / 2, static_cast<int64_t>(total));
  // Matches stay one-to-one.
  std::set<std::pair<float, float>> ends_a, ends_b;
  for (const Correspondence& c : matches) {
    EXPECT_TRUE(ends_a.insert({c.x1, c.y1}).second);
    EXPECT_TRUE(ends_b.insert({c.x2, c.y2}).second);
  }
}

// A look-up whose seed has no anchor of the other image within the snap
// radius plus the refinement's largest move is not refined (its link could
// not snap): B's anchors of the right half removed, those look-ups count as
// out of reach, and the matches away from the cut are the same as with all
// of B's anchors.
TEST(Anchors, LookUpsOutOfReachAreNotRefinedAndChangeNoMatch) {
  TwoViews v;
  const float cut = v.pixels_b.cols / 2.0f;
  AnchorPoints left_b;
  for (const auto& p : v.anchors_b) {
    if (p[0] < cut) left_b.push_back(p);
  }
  const RefinementOptions refinement;
  AnchorMatchStats all_stats, left_stats;
  const auto all = MatchAnchors(v.dense, v.anchors_a, v.anchors_b, v.a, v.b, v.anchor_options, refinement, &all_stats);
  const auto left = MatchAnchors(v.dense, v.anchors_a, left_b, v.a, v.b, v.anchor_options, refinement, &left_stats);
  std::printf("out of reach: %ld of %ld look-ups (all of B's anchors: %ld of %ld)\n",
              static_cast<long>(left_stats.out_of_reach), static_cast<long>(left_stats.looked_up),
              static_cast<long>(all_stats.out_of_reach), static_cast<long>(all_stats.looked_up));
  EXPECT_GT(left_stats.out_of_reach, left_stats.looked_up / 5) << "the seeds in B's right half have no anchor there";
  EXPECT_LT(all_stats.out_of_reach, left_stats.out_of_reach);
  const float margin = static_cast<float>(v.anchor_options.snap_radius + refinement.max_shift) + 25.0f;
  std::set<std::array<float, 4>> far_all, far_left;
  for (const Correspondence& c : all) {
    EXPECT_FALSE(std::isnan(c.x2));
    if (c.x2 < cut - margin) far_all.insert({c.x1, c.y1, c.x2, c.y2});
  }
  for (const Correspondence& c : left) {
    EXPECT_LT(c.x2, cut + v.anchor_options.snap_radius) << "an end snapped to a removed anchor";
    if (c.x2 < cut - margin) far_left.insert({c.x1, c.y1, c.x2, c.y2});
  }
  ASSERT_GT(far_all.size(), 100u);
  EXPECT_EQ(far_left, far_all);
}

// A track joined to a second keypoint of one image (a neighbouring corner
// matched in one pair) is still adjusted: the conflicting match is left out
// of the track, not the whole track dropped.

}  // namespace
}  // namespace rgm
