// Each dataset reader on a tiny fixture written in that dataset's format.
#include "train/readers.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "matcher/flow_io.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

cv::Mat RandomImage(int w, int h, int seed) {
  cv::Mat m(h, w, CV_8UC3);
  cv::theRNG().state = seed;
  cv::randu(m, 0, 255);
  return m;
}

cv::Mat RandomFlow(int w, int h, int seed) {
  cv::Mat f(h, w, CV_32FC2);
  cv::theRNG().state = seed;
  cv::randn(f, 0, 5);
  return f;
}

void Write(const fs::path& path, const cv::Mat& m) {
  fs::create_directories(path.parent_path());
  ASSERT_TRUE(cv::imwrite(path.string(), m)) << path;
}

double MaxDiff(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_INF); }

SpatialAugmentOptions Crop() {
  SpatialAugmentOptions s;
  s.crop_height = 32;
  s.crop_width = 40;
  return s;
}

void ExpectCropSize(DatasetReader& reader) {
  std::mt19937 rng(1);
  const FlowSample s = reader.Sample(rng);
  EXPECT_EQ(s.image0.size(), cv::Size(40, 32));
  EXPECT_EQ(s.flow.size(), cv::Size(40, 32));
  EXPECT_EQ(s.valid.size(), cv::Size(40, 32));
}

TEST(DatasetReaders, FlyingChairs) {
  testing::TempDir dir;
  const fs::path data = fs::path(dir.path()) / "FlyingChairs_release" / "data";
  std::vector<cv::Mat> flows;
  for (int i = 1; i <= 2; ++i) {
    const std::string id = "0000" + std::to_string(i);
    Write(data / (id + "_img1.ppm"), RandomImage(64, 48, i));
    Write(data / (id + "_img2.ppm"), RandomImage(64, 48, 10 + i));
    flows.push_back(RandomFlow(64, 48, i));
    WriteFlo((data / (id + "_flow.flo")).string(), flows.back());
  }
  auto reader = MakeDatasetReader("chairs", dir.path(), Crop());
  ASSERT_EQ(reader->size(), 2u);
  std::mt19937 rng(0);
  const FlowSample s = reader->Load(1, rng);
  EXPECT_EQ(MaxDiff(s.flow, flows[1]), 0.0);
  EXPECT_EQ(cv::countNonZero(s.valid), 64 * 48);
  ExpectCropSize(*reader);
}

TEST(DatasetReaders, CropKeepsTheFlowOfPixelsLeavingItButNotTheirVisibility) {
  FlowSample in;
  in.image0 = RandomImage(64, 48, 1);
  in.image1 = RandomImage(64, 48, 2);
  in.flow = cv::Mat(48, 64, CV_32FC2, cv::Scalar(30.f, 0.f));  // everything moves 30 px right
  in.valid = cv::Mat::ones(48, 64, CV_8U);
  SpatialAugmentOptions o = Crop();
  o.min_log2_scale = o.max_log2_scale = 0;
  o.stretch_prob = o.hflip_prob = 0;
  std::mt19937 rng(3);
  const FlowSample s = SpatialAugment(in, rng, o);
  ASSERT_EQ(s.flow.size(), cv::Size(40, 32));
  EXPECT_EQ(cv::countNonZero(s.valid), 40 * 32) << "flow leaving the crop is still known";
  for (int x = 0; x < 40; ++x) {
    EXPECT_EQ(s.visible.at<uint8_t>(5, x), x + 30 <= 39 ? 1 : 0) << "x " << x;
  }
}

TEST(DatasetReaders, FlyingThings3D) {
  testing::TempDir dir;
  const fs::path root = dir.path();
  const fs::path frames = root / "frames_cleanpass/TRAIN/A/0000/left";
  Write(frames / "0006.png", RandomImage(64, 48, 1));
  Write(frames / "0007.png", RandomImage(64, 48, 2));
  const cv::Mat flow2 = RandomFlow(64, 48, 3);
  std::vector<cv::Mat> c;
  cv::split(flow2, c);
  cv::Mat flow3;
  cv::merge(std::vector<cv::Mat>{c[0], c[1], cv::Mat::zeros(48, 64, CV_32F)}, flow3);
  fs::create_directories(root / "optical_flow/TRAIN/A/0000/into_future/left");
  WritePfm((root / "optical_flow/TRAIN/A/0000/into_future/left/OpticalFlowIntoFuture_0006_L.pfm").string(), flow3);
  auto reader = MakeDatasetReader("things", root.string(), Crop());
  ASSERT_EQ(reader->size(), 1u);  // 0007 has no successor
  std::mt19937 rng(0);
  EXPECT_EQ(MaxDiff(reader->Load(0, rng).flow, flow2), 0.0);
  ExpectCropSize(*reader);
}

TEST(DatasetReaders, Sintel) {
  testing::TempDir dir;
  const fs::path root = dir.path();
  for (int i = 1; i <= 3; ++i) Write(root / ("training/clean/alley_1/frame_000" + std::to_string(i) + ".png"), RandomImage(64, 48, i));
  fs::create_directories(root / "training/flow/alley_1");
  const cv::Mat f1 = RandomFlow(64, 48, 5), f2 = RandomFlow(64, 48, 6);
  WriteFlo((root / "training/flow/alley_1/frame_0001.flo").string(), f1);
  WriteFlo((root / "training/flow/alley_1/frame_0002.flo").string(), f2);
  auto reader = MakeDatasetReader("sintel", root.string(), Crop());
  ASSERT_EQ(reader->size(), 2u);
  std::mt19937 rng(0);
  EXPECT_EQ(MaxDiff(reader->Load(1, rng).flow, f2), 0.0);
  ExpectCropSize(*reader);
}

TEST(DatasetReaders, KittiSparse16BitPng) {
  testing::TempDir dir;
  const fs::path root = dir.path();
  Write(root / "training/image_2/000000_10.png", RandomImage(64, 48, 1));
  Write(root / "training/image_2/000000_11.png", RandomImage(64, 48, 2));
  // u = (R - 2^15) / 64, v = (G - 2^15) / 64, valid = B > 0 (OpenCV writes BGR).
  cv::Mat png(48, 64, CV_16UC3, cv::Scalar(0, 0, 0));
  png.at<cv::Vec3w>(10, 20) = cv::Vec3w(1, 32768 + 64 * 3, 32768 - 64 * 2 + 32);  // u = -1.5, v = 3
  Write(root / "training/flow_occ/000000_10.png", png);
  auto reader = MakeDatasetReader("kitti", root.string(), Crop());
  ASSERT_EQ(reader->size(), 1u);
  std::mt19937 rng(0);
  const FlowSample s = reader->Load(0, rng);
  EXPECT_EQ(cv::countNonZero(s.valid), 1);
  EXPECT_EQ(s.valid.at<uint8_t>(10, 20), 1);
  EXPECT_FLOAT_EQ(s.flow.at<cv::Vec2f>(10, 20)[0], -1.5f);
  EXPECT_FLOAT_EQ(s.flow.at<cv::Vec2f>(10, 20)[1], 3.0f);
  ExpectCropSize(*reader);
}

TEST(DatasetReaders, NpyRoundTrip) {
  testing::TempDir dir;
  cv::Mat m(5, 7, CV_32F);
  cv::randu(m, -10, 10);
  WriteNpy(dir.File("a.npy"), m);
  EXPECT_EQ(MaxDiff(ReadNpy(dir.File("a.npy")), m), 0.0);
  std::ofstream(dir.File("bad.npy")) << "not numpy";
  EXPECT_THROW(ReadNpy(dir.File("bad.npy")), UserError);
}

// TartanAir: fronto-parallel wall at 5 m; frames 15 and 16 are the camera
// moved 0.5 m right (NED y) and 1 m forward (NED x) from frame 0. Hand-computed
// flows with f = 320, c = (320, 240): u = -320 * 0.5 / 5 = -32 px, and
// (p - c) * (5 / 4 - 1) for the forward move.
TEST(DatasetReaders, TartanAirSampledFlowFromDepthAndNedPoses) {
  testing::TempDir dir;
  const fs::path traj = fs::path(dir.path()) / "abandonedfactory/Easy/P000";
  fs::create_directories(traj / "image_left");
  fs::create_directories(traj / "depth_left");
  std::ofstream poses(traj / "pose_left.txt");
  for (int i = 0; i < 17; ++i) {
    const double x = i == 16 ? 1.0 : 0.0, y = i == 15 ? 0.5 : 0.0;
    poses << x << " " << y << " 0 0 0 0 1\n";  // tx ty tz qx qy qz qw
  }
  poses.close();
  const cv::Mat wall(480, 640, CV_32F, cv::Scalar(5.0f));
  for (int i : {0, 15, 16}) {
    char id[16];
    std::snprintf(id, sizeof(id), "%06d", i);
    Write(traj / "image_left" / (std::string(id) + "_left.png"), RandomImage(640, 480, i));
    WriteNpy((traj / "depth_left" / (std::string(id) + "_left_depth.npy")).string(),
             i == 16 ? cv::Mat(480, 640, CV_32F, cv::Scalar(4.0f)) : wall);
  }
  auto reader = MakeDatasetReader("tartanair", dir.path(), Crop());
  ASSERT_EQ(reader->size(), 2u);  // starts 0 and 1 have a frame 15+ later
  bool seen_right = false, seen_forward = false;
  for (unsigned seed = 0; seed < 20 && !(seen_right && seen_forward); ++seed) {
    std::mt19937 rng(seed);
    const FlowSample s = reader->Load(0, rng);
    const cv::Vec2f f = s.flow.at<cv::Vec2f>(100, 400);
    if (std::abs(f[0] + 32) < 1e-3) {
      seen_right = true;
      EXPECT_NEAR(f[1], 0, 1e-3);
      EXPECT_EQ(s.valid.at<uint8_t>(100, 400), 1);
      EXPECT_EQ(s.valid.at<uint8_t>(100, 10), 0);  // moves out of the image
    } else {
      seen_forward = true;
      EXPECT_NEAR(f[0], (400 - 320) * 0.25, 1e-3);
      EXPECT_NEAR(f[1], (100 - 240) * 0.25, 1e-3);
      EXPECT_EQ(s.valid.at<uint8_t>(100, 400), 1);
    }
  }
  EXPECT_TRUE(seen_right && seen_forward);
  ExpectCropSize(*reader);
}

// MegaDepth-style: two pinhole views of a wall at 4 m, the second 2.4 m to
// the right: u = -50 * 2.4 / 4 = -30 px where the target depth agrees (an
// overlap of about half, inside the 0.1-0.7 range); an occluder in the
// target depth removes its pixels from the sparse mask.
TEST(DatasetReaders, MegaDepthSparseDepthConsistency) {
  testing::TempDir dir;
  const fs::path root = dir.path();
  fs::create_directories(root / "sparse");
  fs::create_directories(root / "depths");
  std::ofstream(root / "sparse/cameras.txt") << "1 PINHOLE 64 48 50 50 32 24\n";
  std::ofstream(root / "sparse/images.txt") << "1 1 0 0 0 0 0 0 1 a.jpg\n\n2 1 0 0 0 -2.4 0 0 1 b.jpg\n\n";
  std::ofstream(root / "sparse/points3D.txt") << "";
  Write(root / "images/a.jpg", RandomImage(64, 48, 1));
  Write(root / "images/b.jpg", RandomImage(64, 48, 2));
  WriteNpy((root / "depths/a.npy").string(), cv::Mat(48, 64, CV_32F, cv::Scalar(4.0f)));
  cv::Mat db(48, 64, CV_32F, cv::Scalar(4.0f));
  db(cv::Rect(10, 10, 8, 8)).setTo(2.0f);  // something closer in the target
  WriteNpy((root / "depths/b.npy").string(), db);
  auto reader = MakeDatasetReader("megadepth", root.string(), Crop());
  ASSERT_EQ(reader->size(), 2u);
  std::mt19937 rng(0);
  const FlowSample s = reader->Load(0, rng);  // a -> b
  int valid = 0;
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) {
      if (!s.valid.at<uint8_t>(y, x)) continue;
      ++valid;
      EXPECT_NEAR(s.flow.at<cv::Vec2f>(y, x)[0], -30.0, 1e-3);
    }
  EXPECT_GT(valid, 1400);
  EXPECT_EQ(s.valid.at<uint8_t>(14, 44), 0);  // lands on the occluder at (14, 14) of b
  EXPECT_EQ(s.valid.at<uint8_t>(14, 50), 1);
  EXPECT_EQ(s.valid.at<uint8_t>(10, 2), 0);   // leaves the target image
  ExpectCropSize(*reader);
}

TEST(DatasetReaders, MissingLayoutsNameTheFolder) {
  testing::TempDir dir;
  for (const char* kind : {"chairs", "things", "sintel", "kitti", "tartanair", "megadepth"}) {
    try {
      MakeDatasetReader(kind, dir.path(), Crop());
      ADD_FAILURE() << kind << ": expected a UserError";
    } catch (const UserError& e) {
      EXPECT_NE(std::string(e.what()).find(dir.path()), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(MakeDatasetReader("imagenet", dir.path(), Crop()), UserError);
}

}  // namespace
}  // namespace rgm
