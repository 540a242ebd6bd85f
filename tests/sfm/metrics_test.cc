#include "sfm/metrics.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <limits>

namespace rgm {
namespace {

Model RandomModel() {
  Model m;
  for (int i = 0; i < 6; ++i) {
    ModelImage im;
    im.image_id = i + 1;
    im.name = "im" + std::to_string(i);
    const Eigen::Quaterniond q(Eigen::AngleAxisd(0.2 * i, Eigen::Vector3d(0.1 * i, 1, 0.3).normalized()));
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = Eigen::Vector3d(i, 0.5 * i * i, 2.0 - i);
    m.images[im.image_id] = im;
  }
  return m;
}

// The model mapped by x -> s R x + t: poses R_c R^T, t_c s + ... expressed
// through the camera centres.
Model Transformed(const Model& m, double s, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Model out = m;
  for (auto& [id, im] : out.images) {
    const Eigen::Matrix3d Rc = im.R() * R.transpose();
    const Eigen::Vector3d C = s * R * im.Center() + t;
    const Eigen::Quaterniond q(Rc);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = -Rc * C;
  }
  return out;
}

TEST(Metrics, SimilarityCopyOfGroundTruthHasZeroError) {
  const Model gt = RandomModel();
  const Model est = Transformed(gt, 3.5, Eigen::AngleAxisd(1.0, Eigen::Vector3d::UnitY()).toRotationMatrix(),
                                Eigen::Vector3d(1, 2, 3));
  const AbsoluteErrors e = CompareToGroundTruth(est, gt);
  EXPECT_EQ(e.registered, 6);
  for (double r : e.rotation_deg) EXPECT_LT(r, 1e-6);
  for (double c : e.centre_error) EXPECT_LT(c, 1e-9);
  for (double err : Errors(PairwisePoseErrors(est, gt))) EXPECT_LT(err, 1e-5);
}

TEST(Metrics, KnownRotationOffsetGivesItsAngle) {
  const Model gt = RandomModel();
  Model est = gt;
  auto& im = est.images.at(3);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix() * im.R();
  const Eigen::Vector3d C = im.Center();
  const Eigen::Quaterniond q(R);
  im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
  im.tvec = -R * C;  // same centre, rotated by 2 degrees
  const AbsoluteErrors e = CompareToGroundTruth(est, gt);
  EXPECT_NEAR(e.rotation_deg[2], 2.0, 1e-6);  // image 3 is the third
  EXPECT_NEAR(e.rotation_deg[0], 0.0, 1e-6);
  EXPECT_NEAR(RotationAngleDeg(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()).toRotationMatrix()),
              0.5 * 180 / M_PI, 1e-9);
}

TEST(Metrics, AucOfKnownErrors) {
  // Errors 1, 2, 3, 4 at threshold 5 (np.trapz over (0,0),(1,.25),(2,.5),(3,.75),(4,1),(5,1)):
  // 0.125 + 0.375 + 0.625 + 0.875 + 1 = 3.0 -> 60 %.
  const auto auc = PoseAuc({1, 2, 3, 4}, {5});
  EXPECT_NEAR(auc[0], 60.0, 1e-9);
  EXPECT_NEAR(PoseAuc({0, 0, 0}, {5, 10})[1], 100.0, 1e-9);
  // A failure counts as a miss: half the pairs at 0, half missing.
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_NEAR(PoseAuc({0, inf}, {5})[0], 50.0, 1e-9);
}

TEST(Metrics, UnregisteredImagesMakeFailedPairs) {
  const Model gt = RandomModel();
  Model est = gt;
  est.images.erase(2);
  const auto errors = Errors(PairwisePoseErrors(est, gt));
  EXPECT_EQ(errors.size(), 15u);
  int failures = 0;
  for (double e : errors) failures += std::isinf(e) ? 1 : 0;
  EXPECT_EQ(failures, 5);
}

// Per-image reprojection error: an observation 3 px right and 4 px down of
// its point's projection is 5 px off; an image without observations is left out.
TEST(ImageReprojectionErrors, MeasureObservationsAgainstProjections) {
  Model m;
  m.cameras[1] = MakeCamera(static_cast<int>(CameraModelId::kSimplePinhole), 100, 100, 100.0);
  ModelPoint p;
  p.point3D_id = 7;
  p.xyz = Eigen::Vector3d(0.1, -0.2, 2.0);  // projects to (50 + 100 * 0.05, 50 - 100 * 0.1) = (55, 40)
  m.points.push_back(p);
  ModelImage seen, unseen;
  seen.image_id = 1, unseen.image_id = 2;
  seen.camera_id = unseen.camera_id = 1;
  seen.points2D = {{55.0, 40.0}, {58.0, 44.0}, {10.0, 10.0}};
  seen.point3D_ids = {7, 7, -1};
  unseen.points2D = {{1.0, 1.0}};
  unseen.point3D_ids = {-1};
  m.images[1] = seen;
  m.images[2] = unseen;
  const std::map<int64_t, double> e = ImageReprojectionErrors(m);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_NEAR(e.at(1), 2.5, 1e-9);  // (0 + 5) / 2
}

}  // namespace
}  // namespace rgm
