// EXIF read as COLMAP reads it: the GPS position (signs from the reference
// tags) from a JPEG whose EXIF block is written byte by byte as cameras do.
#include "db/exif.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "tests/support/test_util.h"

namespace rgm {
namespace {

std::string Jpeg() {
  std::vector<uchar> bytes;
  cv::imencode(".jpg", cv::Mat(48, 64, CV_8UC3, cv::Scalar(40, 120, 200)), bytes);
  return std::string(bytes.begin(), bytes.end());
}

TEST(Exif, GpsPositionWithItsSigns) {
  testing::TempDir dir;
  testing::WriteJpegWithGps(dir.File("north.jpg"), Jpeg(), 47.376250, 8.547500, 408.25);
  testing::WriteJpegWithGps(dir.File("south.jpg"), Jpeg(), -33.856800, -151.215300, -12.5);
  const auto north = ReadExifGpsPosition(dir.File("north.jpg"));
  const auto south = ReadExifGpsPosition(dir.File("south.jpg"));
  ASSERT_TRUE(north && south);
  // Seconds are kept to 1/1000: 3e-7 degrees.
  EXPECT_NEAR(north->x(), 47.37625, 1e-6);
  EXPECT_NEAR(north->y(), 8.5475, 1e-6);
  EXPECT_NEAR(north->z(), 408.25, 1e-9);
  EXPECT_NEAR(south->x(), -33.8568, 1e-6);
  EXPECT_NEAR(south->y(), -151.2153, 1e-6);
  EXPECT_NEAR(south->z(), -12.5, 1e-9);
  // Still a JPEG with its size, and none without EXIF.
  EXPECT_EQ(cv::imread(dir.File("north.jpg")).cols, 64);
  std::ofstream(dir.File("plain.jpg"), std::ios::binary) << Jpeg();
  EXPECT_FALSE(ReadExifGpsPosition(dir.File("plain.jpg")).has_value());
  EXPECT_FALSE(ReadExifFocalLengthPixels(dir.File("north.jpg"), 64, 48).has_value());
}

}  // namespace
}  // namespace rgm
