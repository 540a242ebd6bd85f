// sfm/absolute_pose: poses from 2D-3D correspondences with noise and
// outliers, with the focal length known or estimated; refusals with reasons.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "sfm/absolute_pose.h"
#include "sfm/metrics.h"

namespace rgm {
namespace {

struct Scene {
  std::vector<Eigen::Vector2d> points2D;
  std::vector<Eigen::Vector3d> points3D;
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
};

// A SIMPLE_RADIAL camera (f, 320, 240, k) seeing n points 4-8 units away,
// `outliers` of them moved anywhere in the image, the rest with 0.5 px noise.
Scene MakeScene(const Camera& camera, int n, int outliers, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1), depth(4, 8);
  std::normal_distribution<double> noise(0, 0.5);
  Scene s;
  s.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1, -0.1).normalized()).toRotationMatrix();
  s.t = Eigen::Vector3d(0.5, -0.2, 1.0);
  for (int i = 0; i < n; ++i) {
    const double z = depth(rng);
    const Eigen::Vector2d world(u(rng) * 0.55, u(rng) * 0.4);  // on the normalised plane
    const Eigen::Vector3d cam(world.x() * z, world.y() * z, z);
    s.points3D.push_back(s.R.transpose() * (cam - s.t));
    Eigen::Vector2d pixel = camera.WorldToImage(world) + Eigen::Vector2d(noise(rng), noise(rng));
    if (i < outliers) pixel = Eigen::Vector2d((u(rng) + 1) * 320, (u(rng) + 1) * 240);
    s.points2D.push_back(pixel);
  }
  return s;
}

double RotationError(const AbsolutePose& p, const Eigen::Matrix3d& R) {
  const Eigen::Quaterniond q(p.qvec[0], p.qvec[1], p.qvec[2], p.qvec[3]);
  return RotationAngleDeg(q.toRotationMatrix() * R.transpose());
}

TEST(AbsolutePose, KnownCameraPosedThroughOutliers) {
  Camera camera = MakeCamera(static_cast<int>(CameraModelId::kSimpleRadial), 640, 480, 600);
  camera.params[3] = -0.05;
  const Scene s = MakeScene(camera, 400, 160, 1);
  const AbsolutePose p = EstimateAbsolutePose(s.points2D, s.points3D, camera, true, AbsolutePoseOptions());
  ASSERT_TRUE(p.posed) << p.why;
  EXPECT_LT(RotationError(p, s.R), 0.1);
  EXPECT_LT((p.tvec - s.t).norm(), 0.02);
  EXPECT_GE(p.inliers, 235);
  EXPECT_LE(p.inliers, 250);  // the outliers out, but for a few that land near their point
  EXPECT_LT(p.mean_error_px, 1.5);
  EXPECT_EQ(p.camera.params, camera.params);
}

TEST(AbsolutePose, UnknownFocalLengthAndDistortionEstimated) {
  Camera truth = MakeCamera(static_cast<int>(CameraModelId::kSimpleRadial), 640, 480, 910);
  truth.params[3] = 0.04;
  const Scene s = MakeScene(truth, 500, 150, 2);
  // Starts from 1.2 x the longer side, no distortion: both estimated.
  const Camera guess = MakeCamera(static_cast<int>(CameraModelId::kSimpleRadial), 640, 480, 1.2 * 640);
  const AbsolutePose p = EstimateAbsolutePose(s.points2D, s.points3D, guess, false, AbsolutePoseOptions());
  ASSERT_TRUE(p.posed) << p.why;
  EXPECT_NEAR(p.camera.MeanFocalLength(), 910, 0.02 * 910);
  EXPECT_NEAR(p.camera.params[3], 0.04, 0.02);
  EXPECT_LT(RotationError(p, s.R), 0.3);
  EXPECT_GE(p.inliers, 330);
}

TEST(AbsolutePose, TooFewOrNoConsistentCorrespondencesAreRefusedWithTheReason) {
  const Camera camera = MakeCamera(static_cast<int>(CameraModelId::kSimpleRadial), 640, 480, 600);
  Scene s = MakeScene(camera, 20, 0, 3);
  AbsolutePose p = EstimateAbsolutePose(s.points2D, s.points3D, camera, true, AbsolutePoseOptions());
  EXPECT_FALSE(p.posed);
  EXPECT_NE(p.why.find("20 correspondences"), std::string::npos) << p.why;
  s = MakeScene(camera, 300, 300, 4);  // every one an outlier
  p = EstimateAbsolutePose(s.points2D, s.points3D, camera, true, AbsolutePoseOptions());
  EXPECT_FALSE(p.posed);
  EXPECT_NE(p.why.find("inliers"), std::string::npos) << p.why;
}

}  // namespace
}  // namespace rgm
