// matcher/masks: COLMAP's mask files read with clear errors; points and
// matches on black pixels dropped.
#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "matcher/masks.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

TEST(Masks, ReadAsCOLMAPNamesThemAndRefuseMissingOrMisSized) {
  testing::TempDir dir;
  std::filesystem::create_directories(dir.File("sub"));
  cv::Mat m(40, 60, CV_8UC3, cv::Scalar(255, 255, 255));
  m(cv::Rect(0, 0, 30, 40)).setTo(cv::Scalar(0, 0, 0));
  m.at<cv::Vec3b>(5, 40) = cv::Vec3b(0, 0, 7);  // not black: kept
  ASSERT_TRUE(cv::imwrite(dir.File("sub/a.jpg.png"), m));
  EXPECT_EQ(MaskPath(dir.path(), "sub/a.jpg"), dir.File("sub/a.jpg.png"));
  const cv::Mat mask = ReadMask(dir.path(), "sub/a.jpg", cv::Size(60, 40));
  EXPECT_FALSE(Unmasked(mask, 29.9f, 10.0f));
  EXPECT_TRUE(Unmasked(mask, 30.0f, 10.0f));
  EXPECT_TRUE(Unmasked(mask, 40.5f, 5.5f));
  EXPECT_FALSE(Unmasked(mask, 60.0f, 5.0f));  // outside
  EXPECT_TRUE(Unmasked(cv::Mat(), 1e6f, 1e6f));
  try {
    ReadMask(dir.path(), "sub/b.jpg", cv::Size(60, 40));
    ADD_FAILURE() << "a missing mask was read";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find(dir.File("sub/b.jpg.png")), std::string::npos) << e.what();
  }
  try {
    ReadMask(dir.path(), "sub/a.jpg", cv::Size(61, 40));
    ADD_FAILURE() << "a mis-sized mask was read";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find("60x40"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("61x40"), std::string::npos) << e.what();
  }
}

TEST(Masks, PointsAndMatchEndsOnBlackPixelsGo) {
  cv::Mat left_black(10, 10, CV_8U, cv::Scalar(255));
  left_black(cv::Rect(0, 0, 5, 10)).setTo(0);
  const std::vector<std::array<float, 2>> points = {{1, 1}, {6, 1}, {4.9f, 9}, {5.1f, 9}};
  const auto kept = KeepUnmasked(points, left_black);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_EQ(kept[0][0], 6);
  EXPECT_EQ(kept[1][0], 5.1f);
  std::vector<Correspondence> matches = {{6, 1, 1, 1, 1}, {1, 1, 6, 1, 1}, {6, 2, 6, 2, 1}};
  EXPECT_EQ(DropMaskedMatches(&matches, left_black, cv::Mat()), 1);
  ASSERT_EQ(matches.size(), 2u);
  EXPECT_EQ(DropMaskedMatches(&matches, cv::Mat(), left_black), 1);
  ASSERT_EQ(matches.size(), 1u);
  EXPECT_EQ(matches[0].y1, 2);
}

}  // namespace
}  // namespace rgm
