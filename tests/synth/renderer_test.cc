#include "synth/renderer.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

namespace rgm {
namespace {

PinholeCamera Camera(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  PinholeCamera c;
  c.width = 64;
  c.height = 48;
  c.fx = c.fy = 50;
  c.cx = 31.5;
  c.cy = 23.5;
  c.R = R;
  c.t = t;
  return c;
}

// A fronto-parallel plane at depth 4; camera 2 moved 0.4 to the right:
// every pixel's flow is -f * 0.4 / 4 = -5 px in x, hand-computed.
TEST(Renderer, FlowFromDepthMatchesHandComputedValues) {
  Scene scene;
  scene.textures.push_back(cv::Mat(64, 64, CV_8UC3, cv::Scalar(100, 150, 200)));
  scene.quads.push_back({{-20, -20, 4}, {40, 0, 0}, {0, 40, 0}, 0, 1, 1});
  const PinholeCamera a = Camera(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  const PinholeCamera b = Camera(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-0.4, 0, 0));  // centre at x = +0.4
  const RenderResult r = Render(scene, a, false);
  EXPECT_NEAR(r.depth.at<float>(10, 10), 4.0f, 1e-5);
  const cv::Mat flow = FlowFromDepth(r.depth, a, b);
  for (const cv::Point p : {cv::Point(0, 0), cv::Point(40, 30), cv::Point(63, 47)}) {
    EXPECT_NEAR(flow.at<cv::Vec2f>(p)[0], -5.0f, 1e-4);
    EXPECT_NEAR(flow.at<cv::Vec2f>(p)[1], 0.0f, 1e-4);
  }
  // A rotation about the optical axis by 90 degrees: pixel (cx + 10, cy) goes to (cx, cy + 10).
  const Eigen::Matrix3d Rz = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const cv::Mat rot = FlowFromDepth(r.depth, a, Camera(Rz, Eigen::Vector3d::Zero()));
  const cv::Vec2f f = rot.at<cv::Vec2f>(23, 41);  // x = 41 = cx + 9.5, y = 23 = cy - 0.5
  EXPECT_NEAR(41 + f[0], 31.5 + 0.5, 1e-4);
  EXPECT_NEAR(23 + f[1], 23.5 + 9.5, 1e-4);
}

// A small square close to camera 1 hides part of the back plane from camera
// 2: exactly the hidden pixels fail the forward-backward check.
TEST(Renderer, ForwardBackwardMaskMarksTheOccludedRegion) {
  Scene scene;
  scene.textures.push_back(cv::Mat(64, 64, CV_8UC3, cv::Scalar(100, 150, 200)));
  scene.quads.push_back({{-20, -20, 8}, {40, 0, 0}, {0, 40, 0}, 0, 1, 1});       // back plane, depth 8
  scene.quads.push_back({{-0.5, -0.5, 2}, {1, 0, 0}, {0, 1, 0}, 0, 1, 1});      // occluder, depth 2
  const PinholeCamera a = Camera(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  const PinholeCamera b = Camera(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-1.0, 0, 0));
  FlowSample s = RenderPair(scene, a, b);
  // The occluder covers x in [19, 44] of view 1 and [-6, 19] of view 2; the
  // back plane moves by -6.25 px. Back-plane pixels of view 1 with
  // x - 6.25 in [-6, 19], i.e. x in [0.25, 19), are hidden in view 2.
  const int y = 24;
  EXPECT_EQ(s.valid.at<uint8_t>(y, 5), 0) << "hidden behind the occluder in view 2";
  EXPECT_EQ(s.valid.at<uint8_t>(y, 15), 0);
  EXPECT_EQ(s.valid.at<uint8_t>(y, 30), 1) << "the occluder itself is visible in both";
  EXPECT_EQ(s.valid.at<uint8_t>(y, 50), 1) << "back plane visible in both";
  EXPECT_EQ(s.valid.at<uint8_t>(5, 50), 1) << "above the occluder: visible";
  EXPECT_EQ(s.valid.at<uint8_t>(5, 3), 0) << "leaves view 2 on the left";
}

TEST(Renderer, RandomScenesRenderTextureEverywhere) {
  std::mt19937 rng(4);
  const Scene scene = RandomScene(rng, nullptr);
  const PinholeCamera cam = PinholeCamera::LookAt({0, 0, -3}, {0, 0, 2}, 0.1, 64, 48, 40);
  const RenderResult r = Render(scene, cam);
  EXPECT_EQ(cv::countNonZero(r.depth > 0), 64 * 48);  // a closed room: every ray hits
  cv::Scalar mean, stddev;
  cv::meanStdDev(r.image, mean, stddev);
  EXPECT_GT(stddev[0], 5.0);
}

}  // namespace
}  // namespace rgm
