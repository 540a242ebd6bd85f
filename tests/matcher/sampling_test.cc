#include "matcher/sampling.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "matcher/dense_match_store.h"
#include "matcher/flow_io.h"
#include "matcher/sampling.h"
#include "network/weights.h"
#include "pipeline/match_cache.h"
#include "pipeline/stages.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

TEST(Sampling, DrawsFromCertainPixelsInColmapCoordinates) {
  DenseMatch m;
  m.flow_ab = cv::Mat(40, 60, CV_32FC2, cv::Scalar(5, -2));
  m.flow_ba = cv::Mat(40, 60, CV_32FC2, cv::Scalar(-5, 2));
  m.certainty_ab = cv::Mat::zeros(40, 60, CV_32F);
  m.certainty_ba = cv::Mat::zeros(40, 60, CV_32F);
  m.certainty_ab(cv::Rect(10, 10, 20, 20)).setTo(1.0f);  // only this block is certain
  SamplingOptions o;
  o.min_certainty = 0.5;  // callers resolve -1 (the matcher's threshold) first
  o.num_matches = 200;
  const auto matches = SampleMatches(m, o);
  ASSERT_GT(matches.size(), 100u);
  for (const auto& c : matches) {
    EXPECT_GE(c.x1, 10.5f);
    EXPECT_LE(c.x1, 29.5f);
    EXPECT_NEAR(c.x2 - c.x1, 5.0f, 1e-5);
    EXPECT_NEAR(c.y2 - c.y1, -2.0f, 1e-5);
    EXPECT_EQ(c.x1 - std::floor(c.x1), 0.5f);  // pixel centres at .5
  }
}

TEST(Sampling, BalancedSamplingSpreadsMatches) {
  // Certain everywhere, far more certain in a central block: a certainty-
  // weighted draw piles matches into the block, the KDE balancing spreads them.
  DenseMatch m;
  m.flow_ab = cv::Mat(200, 200, CV_32FC2, cv::Scalar(0, 0));
  m.flow_ba = m.flow_ab.clone();
  m.certainty_ab = cv::Mat(200, 200, CV_32F, cv::Scalar(0.05));
  m.certainty_ab(cv::Rect(80, 80, 40, 40)).setTo(1.0f);
  m.certainty_ba = cv::Mat::zeros(200, 200, CV_32F);
  SamplingOptions balanced, plain;
  balanced.num_matches = plain.num_matches = 2000;
  balanced.certainty_saturation = plain.certainty_saturation = 1.1;  // keep certainties as weights
  balanced.min_certainty = plain.min_certainty = 0.01;
  plain.balanced = false;
  auto block_share = [](const std::vector<Correspondence>& v) {
    int n = 0;
    for (const auto& c : v) n += (c.x1 > 80 && c.x1 < 120 && c.y1 > 80 && c.y1 < 120) ? 1 : 0;
    return static_cast<double>(n) / v.size();
  };
  const double with_kde = block_share(SampleMatches(m, balanced)), without = block_share(SampleMatches(m, plain));
  EXPECT_LT(with_kde, 0.5 * without) << with_kde << " vs " << without;
  EXPECT_GT(with_kde, 0.0);
}

}  // namespace
}  // namespace rgm
