#include "sfm/keypoint_merging.h"

#include <gtest/gtest.h>

#include <random>

namespace rgm {
namespace {

// Three images seeing the same 3 points through pure translations: pair
// locations jitter by less than a cell, so every point becomes one keypoint
// per image and one track of length 3.
TEST(Tracks, MergesPairLocationsIntoSharedKeypoints) {
  std::vector<std::array<float, 2>> points = {{10.f, 22.f}, {50.f, 62.f}, {90.f, 30.f}};  // +1: cell centres
  const float shift[3] = {0.f, 100.f, 200.f};
  std::vector<PairCorrespondences> pairs;
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> jitter(-0.3f, 0.3f);
  for (int a = 0; a < 3; ++a) {
    for (int b = a + 1; b < 3; ++b) {
      PairCorrespondences p{a, b, {}};
      for (const auto& q : points) {
        p.matches.push_back({q[0] + shift[a] + 1.0f + jitter(rng), q[1] + 1.0f, q[0] + shift[b] + 1.0f + jitter(rng),
                             q[1] + 1.0f, 1.0f});
      }
      pairs.push_back(p);
    }
  }
  KeypointMergeOptions o;
  o.cell_size = 4.0;
  const MergedMatches m = MergeCorrespondences(3, pairs, o);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(m.keypoints[i].size(), 3u) << "image " << i;
  for (const auto& p : m.pairs) EXPECT_EQ(p.matches.size(), 3u);
  const TrackStats s = ComputeTrackStats(m.keypoints, m.pairs);
  EXPECT_EQ(s.num_tracks, 3);
  EXPECT_DOUBLE_EQ(s.mean_length, 3.0);
  EXPECT_LT(m.mean_snap_distance, 0.5);
}

TEST(Tracks, AtMostOneMatchPerKeypointPerPairKeepingTheBest) {
  // Two candidate partners for one keypoint: the better supported wins.
  PairCorrespondences p{0, 1, {}};
  p.matches.push_back({5.f, 5.f, 50.f, 50.f, 0.9f});
  p.matches.push_back({5.5f, 5.2f, 80.f, 80.f, 0.3f});
  const MergedMatches m = MergeCorrespondences(2, {p}, KeypointMergeOptions{});
  ASSERT_EQ(m.keypoints[0].size(), 1u);
  ASSERT_EQ(m.pairs[0].matches.size(), 1u);
  const auto& kp = m.keypoints[1][m.pairs[0].matches[0][1]];
  EXPECT_NEAR(kp[0], 50.f, 1e-4);
}

TEST(Tracks, CapKeepsTheBestSupportedKeypoints) {
  PairCorrespondences p{0, 1, {}};
  for (int i = 0; i < 100; ++i) {
    const float score = i < 10 ? 1.0f : 0.01f;
    p.matches.push_back({10.f * i + 1, 1.f, 10.f * i + 1, 1.f, score});
  }
  KeypointMergeOptions o;
  o.max_keypoints = 10;
  const MergedMatches m = MergeCorrespondences(2, {p}, o);
  EXPECT_EQ(m.keypoints[0].size(), 10u);
  for (const auto& k : m.keypoints[0]) EXPECT_LT(k[0], 100.f);
}

}  // namespace
}  // namespace rgm
