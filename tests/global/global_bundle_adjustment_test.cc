// rgm's robust bundle adjustment of a triangulated model (AdjustModel): with
// one camera per image the distortion of each image's camera stays as it
// was and its focal length is refined; a camera shared by the images has
// its distortion refined too.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "global/global_bundle_adjustment.h"
#include "sfm/model_io.h"

namespace rgm {
namespace {

constexpr double kFocal = 500, kCx = 320, kCy = 240;

// Cameras on a 60-degree arc of radius 6 looking at a cloud of points about
// the origin, their observations projected exactly (SIMPLE_RADIAL with
// `k`); every camera of the model starts at `start_focal` with k = 0, the
// points 2 % of the cloud off.
Model ArcModel(bool camera_per_image, double k, double start_focal) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> n(0, 0.02);
  Model m;
  const int images = 6;
  for (int i = 0; i < images; ++i) {
    const double a = (-30 + 12 * i) * M_PI / 180;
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
  for (int p = 0; p < 400; ++p) {
    const Eigen::Vector3d X(2 * u(rng), 1.5 * u(rng), 2 * u(rng));
    ModelPoint point;
    point.point3D_id = p + 1;
    point.xyz = X + Eigen::Vector3d(n(rng), n(rng), n(rng));
    for (auto& [id, im] : m.images) {
      const Eigen::Vector3d c = im.R() * X + im.tvec;
      const double px = c.x() / c.z(), py = c.y() / c.z(), d = k * (px * px + py * py);
      const Eigen::Vector2d pixel(kFocal * (px + px * d) + kCx, kFocal * (py + py * d) + kCy);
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

}  // namespace
}  // namespace rgm
