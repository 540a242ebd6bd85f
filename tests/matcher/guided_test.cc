#include "matcher/guided.h"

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

TEST(Guided, ProposalsFollowChainsThroughThirdImages) {
  // Image 0's point (10, 10) is (20, 20) in image 1 and (30, 30) in image 2.
  const std::vector<std::pair<int, int>> pairs = {{0, 1}, {2, 1}, {0, 2}};
  std::vector<std::vector<Correspondence>> matches(3);
  matches[0] = {{10.5f, 10.5f, 20.5f, 20.5f, 0.9f}, {40.5f, 40.5f, 50.5f, 50.5f, 0.8f}};
  matches[1] = {{30.5f, 30.5f, 20.5f, 20.5f, 0.5f}, {60.5f, 60.5f, 50.5f, 50.5f, 0.7f}};
  matches[2] = {{40.5f, 40.5f, 60.5f, 60.5f, 1.0f}};  // (40, 40) already matched directly
  const auto proposals = ProposeThroughTracks(pairs, matches);
  ASSERT_EQ(proposals.size(), 3u);
  ASSERT_EQ(proposals[2].size(), 1u);
  EXPECT_FLOAT_EQ(proposals[2][0].x1, 10.5f);
  EXPECT_FLOAT_EQ(proposals[2][0].x2, 30.5f);
  EXPECT_FLOAT_EQ(proposals[2][0].score, 0.9f * 0.5f);
  // (2, 1) through 0: image 2's (30, 30) -> 0's (10, 10) -> 1's (20, 20) is
  // already matched; (60, 60) -> (40, 40) -> (50, 50) too.
  EXPECT_TRUE(proposals[1].empty());
  // (0, 1) through 2: both of image 0's points already matched.
  EXPECT_TRUE(proposals[0].empty());
}

}  // namespace
}  // namespace rgm
