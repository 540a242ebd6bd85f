// rgm's robust bundle adjustment of a triangulated model (AdjustModel): with
// one camera per image the distortion of each image's camera stays as it
// was and its focal length is refined; a camera shared by the images has
// its distortion refined too, and its principal point where the views pin
// it and it is off the centre (held where it is the centre, where the views
// do not pin it, or where an earlier adjustment of the run decided so).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <algorithm>
#include <random>
#include <vector>

#include "global/bundle_internal.h"
#include "global/global_bundle_adjustment.h"
#include "sfm/model_io.h"

namespace rgm {
namespace {

constexpr double kFocal = 500, kCx = 320, kCy = 240;

// The views of ArcModel.
struct Arc {
  int images = 6;
  double step_deg = 12;              // between neighbouring cameras, the arc centred on the cloud
  Eigen::Vector2d principal_point{kCx, kCy};  // the true one (the model's cameras start at the centre)
  double noise_px = 0;               // Gaussian, on each observation
  int points = 400;
};

// Cameras on an arc of radius 6 (60 degrees by default) looking at a cloud
// of points about the origin, their observations projected (SIMPLE_RADIAL
// with `k`); every camera of the model starts at `start_focal` with k = 0
// and the principal point at the image centre, the points 2 % of the cloud
// off.
Model ArcModel(bool camera_per_image, double k, double start_focal, const Arc& arc = Arc()) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> n(0, 0.02), pixel_noise(0, 1);
  Model m;
  const int images = arc.images;
  for (int i = 0; i < images; ++i) {
    const double a = (-0.5 * (images - 1) + i) * arc.step_deg * M_PI / 180;
    const Eigen::Vector3d centre(6 * std::sin(a), 0.3 * u(rng), -6 * std::cos(a));
    const Eigen::Vector3d z = (-centre).normalized(), x = Eigen::Vector3d::UnitY().cross(z).normalized();
    Eigen::Matrix3d R;
    R.row(0) = x.transpose();
    R.row(1) = z.cross(x).transpose();
    R.row(2) = z.transpose();
    ModelImage im;
    im.image_id = i + 1;
    im.camera_id = camera_per_image ? i + 1 : 1;
    im.name = "image" + std::to_string(i) + ".png";
    const Eigen::Quaterniond q(R);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = -R * centre;
    m.images[im.image_id] = im;
    if (!m.cameras.count(im.camera_id)) {
      Camera c;
      c.camera_id = im.camera_id;
      c.model_id = static_cast<int>(CameraModelId::kSimpleRadial);
      c.width = 640;
      c.height = 480;
      c.params = {start_focal, kCx, kCy, 0.0};
      m.cameras[c.camera_id] = c;
    }
  }
  for (int p = 0; p < arc.points; ++p) {
    const Eigen::Vector3d X(2 * u(rng), 1.5 * u(rng), 2 * u(rng));
    ModelPoint point;
    point.point3D_id = p + 1;
    point.xyz = X + Eigen::Vector3d(n(rng), n(rng), n(rng));
    for (auto& [id, im] : m.images) {
      const Eigen::Vector3d c = im.R() * X + im.tvec;
      const double px = c.x() / c.z(), py = c.y() / c.z(), d = k * (px * px + py * py);
      const Eigen::Vector2d pixel =
          Eigen::Vector2d(kFocal * (px + px * d), kFocal * (py + py * d)) + arc.principal_point +
          arc.noise_px * Eigen::Vector2d(pixel_noise(rng), pixel_noise(rng));
      if (pixel.x() < 0 || pixel.x() > 640 || pixel.y() < 0 || pixel.y() > 480) continue;
      point.track.emplace_back(id, static_cast<int>(im.points2D.size()));
      im.points2D.push_back(pixel);
      im.point3D_ids.push_back(point.point3D_id);
    }
    point.track_length = static_cast<int64_t>(point.track.size());
    if (point.track.size() >= 3) {
      m.points.push_back(point);
    } else {
      for (const auto& [id, index] : point.track) m.images.at(id).point3D_ids[index] = -1;
    }
  }
  for (auto& [id, im] : m.images) {
    im.num_points2D = static_cast<int64_t>(im.points2D.size());
    im.num_points3D = 0;
    for (int64_t pid : im.point3D_ids) im.num_points3D += pid >= 0;
  }
  return m;
}

TEST(GlobalBundleAdjustment, OneCameraPerImageRefinesTheFocalLengthAndHoldsTheDistortion) {
  Model m = ArcModel(true, 0.0, 1.1 * kFocal);
  ASSERT_EQ(m.cameras.size(), 6u);
  ASSERT_GT(m.points.size(), 200u);
  AdjustModel(GlobalBundleOptions{}, &m);
  for (const auto& [id, camera] : m.cameras) {
    EXPECT_EQ(camera.params[3], 0.0) << "camera " << id << ": the distortion of a one-image camera moved";
    EXPECT_NEAR(camera.params[0], kFocal, 0.03 * kFocal) << "camera " << id << ": focal length not refined";
  }
}

TEST(GlobalBundleAdjustment, ASharedCameraHasItsDistortionRefined) {
  Model m = ArcModel(false, 0.05, 1.05 * kFocal);
  ASSERT_EQ(m.cameras.size(), 1u);
  AdjustModel(GlobalBundleOptions{}, &m);
  const Camera& camera = m.cameras.at(1);
  EXPECT_NEAR(camera.params[3], 0.05, 0.01);
  EXPECT_NEAR(camera.params[0], kFocal, 0.01 * kFocal);
}

// Rotation error of each image against the arc's true poses, median (deg).
double MedianRotationErrorDeg(const Model& m, const Model& truth) {
  std::vector<double> e;
  for (const auto& [id, im] : m.images) {
    const Eigen::Matrix3d d = im.R() * truth.images.at(id).R().transpose();
    e.push_back(Eigen::AngleAxisd(d).angle() * 180 / M_PI);
  }
  std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
  return e[e.size() / 2];
}

Arc OffCentre() {
  Arc arc;
  arc.principal_point = Eigen::Vector2d(kCx + 6, kCy - 5);  // 0.9 deg off at f = 500
  arc.noise_px = 0.1;
  arc.points = 2000;
  return arc;
}

TEST(GlobalBundleAdjustment, AnOffCentrePrincipalPointTheViewsPinIsRefined) {
  const Model truth = ArcModel(false, 0.0, kFocal, OffCentre());
  Model held = truth, refined = truth;
  GlobalBundleOptions hold;
  hold.principal_point_max_sigma_deg = 0;
  AdjustModel(hold, &held);
  EXPECT_EQ(held.cameras.at(1).params[1], kCx);
  const GlobalBundleReport r = AdjustModel(GlobalBundleOptions{}, &refined);
  ASSERT_EQ(r.principal_points.count(1), 1u);
  const GlobalBundleReport::PrincipalPoint& pp = r.principal_points.at(1);
  EXPECT_TRUE(pp.decided);
  EXPECT_TRUE(pp.refined);
  EXPECT_LT(pp.sigma_deg, 0.3);
  EXPECT_GT(pp.shift_deg, 0.5);
  const Camera& c = refined.cameras.at(1);
  EXPECT_NEAR(c.params[1], OffCentre().principal_point.x(), 1.0);
  EXPECT_NEAR(c.params[2], OffCentre().principal_point.y(), 1.0);
  EXPECT_EQ(pp.after, Eigen::Vector2d(c.params[1], c.params[2]));
  // Held, the rotations absorb the offset.
  const double held_error = MedianRotationErrorDeg(held, truth), refined_error = MedianRotationErrorDeg(refined, truth);
  EXPECT_LT(refined_error, 0.5 * held_error) << "held " << held_error << " deg, refined " << refined_error << " deg";
}

// A step farther than a lens puts the principal point is the views trading
// it against something else (a rendered street of rgm's matches: its height
// against a common pitch of a level line of cameras, a 4.9 deg step, and
// refined, a complete-looking wrong model): held, whatever the views say.
// Here the arc's is truly 3.4 deg off; allowed that far, it is refined.
TEST(GlobalBundleAdjustment, APrincipalPointStepFartherThanTheBoundIsHeld) {
  Arc arc = OffCentre();
  arc.principal_point = Eigen::Vector2d(kCx + 30, kCy);  // 3.4 deg off at f = 500
  Model held = ArcModel(false, 0.0, kFocal, arc), refined = held;
  const GlobalBundleReport r = AdjustModel(GlobalBundleOptions{}, &held);
  ASSERT_EQ(r.principal_points.count(1), 1u);
  const GlobalBundleReport::PrincipalPoint& pp = r.principal_points.at(1);
  EXPECT_LT(pp.sigma_deg, 0.3);
  EXPECT_GT(pp.shift_deg, GlobalBundleOptions{}.principal_point_max_shift_deg);
  EXPECT_TRUE(pp.decided);
  EXPECT_FALSE(pp.refined);
  EXPECT_EQ(held.cameras.at(1).params[1], kCx);
  GlobalBundleOptions far;
  far.principal_point_max_shift_deg = 10;
  const GlobalBundleReport r_far = AdjustModel(far, &refined);
  ASSERT_EQ(r_far.principal_points.count(1), 1u);
  EXPECT_TRUE(r_far.principal_points.at(1).refined);
  EXPECT_NEAR(refined.cameras.at(1).params[1], arc.principal_point.x(), 1.0);
}

TEST(GlobalBundleAdjustment, ACentredPrincipalPointIsHeld) {
  Arc arc = OffCentre();
  arc.principal_point = Eigen::Vector2d(kCx, kCy);
  Model m = ArcModel(false, 0.0, kFocal, arc);
  const GlobalBundleReport r = AdjustModel(GlobalBundleOptions{}, &m);
  ASSERT_EQ(r.principal_points.count(1), 1u);
  EXPECT_TRUE(r.principal_points.at(1).decided);
  EXPECT_FALSE(r.principal_points.at(1).refined);
  EXPECT_LT(r.principal_points.at(1).shift_deg, 0.2);
  EXPECT_EQ(m.cameras.at(1).params[1], kCx);
  EXPECT_EQ(m.cameras.at(1).params[2], kCy);
}

TEST(GlobalBundleAdjustment, APrincipalPointTheViewsDoNotPinIsHeld) {
  Arc arc = OffCentre();
  arc.images = 3;
  arc.step_deg = 4;
  arc.noise_px = 1.0;
  arc.points = 400;
  Model m = ArcModel(false, 0.0, kFocal, arc);
  const GlobalBundleReport r = AdjustModel(GlobalBundleOptions{}, &m);
  ASSERT_EQ(r.principal_points.count(1), 1u);
  EXPECT_GT(r.principal_points.at(1).sigma_deg, 0.3);
  EXPECT_FALSE(r.principal_points.at(1).decided);
  EXPECT_FALSE(r.principal_points.at(1).refined);
  EXPECT_EQ(m.cameras.at(1).params[1], kCx);
}

TEST(GlobalBundleAdjustment, AnEarlierDecisionOfTheRunIsFollowed) {
  GlobalBundleOptions o;
  o.principal_point_decided[1] = false;  // held, although the views pin it off the centre
  Model held = ArcModel(false, 0.0, kFocal, OffCentre());
  EXPECT_TRUE(AdjustModel(o, &held).principal_points.empty());
  EXPECT_EQ(held.cameras.at(1).params[1], kCx);
  o.principal_point_decided[1] = true;  // refined in the rounds, not checked again
  o.principal_point_max_sigma_deg = 1e-9;
  Model refined = ArcModel(false, 0.0, kFocal, OffCentre());
  EXPECT_TRUE(AdjustModel(o, &refined).principal_points.empty());
  EXPECT_NEAR(refined.cameras.at(1).params[1], OffCentre().principal_point.x(), 1.0);
}

TEST(GlobalBundleAdjustment, OneCameraPerImageHoldsItsPrincipalPoint) {
  Model m = ArcModel(true, 0.0, kFocal, OffCentre());
  const GlobalBundleReport r = AdjustModel(GlobalBundleOptions{}, &m);
  EXPECT_TRUE(r.principal_points.empty());
  for (const auto& [id, camera] : m.cameras) EXPECT_EQ(camera.params[1], kCx) << "camera " << id;
}

// A projection through the centre fits as well behind the camera as in
// front: the residual has no value there, so Ceres turns down any step that
// takes a point behind a camera (an adjustment of the 100-image scaling
// collection once ended with every observation over 12 px without this).
TEST(GlobalBundleAdjustment, TheResidualHasNoValueBehindTheCamera) {
  const Eigen::Vector2d observed(400, 200);
  std::unique_ptr<ceres::CostFunction> cost(
      bundle_internal::MakeResidual(static_cast<int>(CameraModelId::kSimpleRadial), observed));
  const double angle_axis[3] = {0.1, -0.2, 0.05};
  const double centre[3] = {0.5, -0.3, 1.0};
  const double params[4] = {kFocal, kCx, kCy, 0.0};
  // The point on the observation's ray, 4 units in front; its mirror behind.
  Eigen::Vector3d ray_cam((observed.x() - kCx) / kFocal, (observed.y() - kCy) / kFocal, 1.0);
  Eigen::Vector3d aa(angle_axis[0], angle_axis[1], angle_axis[2]);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(aa.norm(), aa.normalized()).toRotationMatrix();
  const Eigen::Vector3d c(centre[0], centre[1], centre[2]);
  const Eigen::Vector3d front = c + 4 * (R.transpose() * ray_cam), behind = c - 4 * (R.transpose() * ray_cam);
  double r[2];
  const double* blocks_front[4] = {angle_axis, centre, front.data(), params};
  ASSERT_TRUE(cost->Evaluate(blocks_front, r, nullptr));
  EXPECT_NEAR(r[0], 0, 1e-9);
  EXPECT_NEAR(r[1], 0, 1e-9);
  const double* blocks_behind[4] = {angle_axis, centre, behind.data(), params};
  EXPECT_FALSE(cost->Evaluate(blocks_behind, r, nullptr));
}

}  // namespace
}  // namespace rgm
