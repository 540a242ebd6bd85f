#include "synth/scene.h"

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "synth/random.h"

namespace rgm {
namespace {

Eigen::Matrix3d RandomRotation(std::mt19937& rng, double max_angle) {
  Eigen::Vector3d axis(Uniform(rng, -1, 1), Uniform(rng, -1, 1), Uniform(rng, -1, 1));
  if (axis.norm() < 1e-6) axis = Eigen::Vector3d::UnitY();
  return Eigen::AngleAxisd(Uniform(rng, -max_angle, max_angle), axis.normalized()).toRotationMatrix();
}

cv::Mat CropTexture(std::mt19937& rng, const cv::Mat& photo, int size) {
  const int side = std::min(photo.cols, photo.rows);
  const int crop = std::max(64, static_cast<int>(side * Uniform(rng, 0.3, 1.0)));
  const int x = rng() % std::max(1, photo.cols - crop + 1), y = rng() % std::max(1, photo.rows - crop + 1);
  cv::Mat tex;
  cv::resize(photo(cv::Rect(x, y, std::min(crop, photo.cols), std::min(crop, photo.rows))), tex, cv::Size(size, size), 0,
             0, cv::INTER_AREA);
  return tex;
}
}  // namespace

void Scene::AddBox(const Eigen::Vector3d& c, const Eigen::Vector3d& h, const Eigen::Matrix3d& R, int texture,
                   double repeat) {
  const Eigen::Vector3d ax = R.col(0) * h.x(), ay = R.col(1) * h.y(), az = R.col(2) * h.z();
  // Each face: origin corner and two edges, outward normals irrelevant
  // (the renderer is two-sided).
  quads.push_back({c - ax - ay - az, 2 * ax, 2 * ay, texture, repeat, repeat});
  quads.push_back({c - ax - ay + az, 2 * ax, 2 * ay, texture, repeat, repeat});
  quads.push_back({c - ax - ay - az, 2 * ax, 2 * az, texture, repeat, repeat});
  quads.push_back({c - ax + ay - az, 2 * ax, 2 * az, texture, repeat, repeat});
  quads.push_back({c - ax - ay - az, 2 * ay, 2 * az, texture, repeat, repeat});
  quads.push_back({c + ax - ay - az, 2 * ay, 2 * az, texture, repeat, repeat});
}

cv::Mat ProceduralTexture(std::mt19937& rng, int size) {
  cv::Mat tex(size, size, CV_8UC3);
  auto colour = [&]() { return cv::Scalar(rng() % 256, rng() % 256, rng() % 256); };
  tex.setTo(colour());
  // Large soft blobs, then mid-size shapes, then fine marks.
  for (int i = 0; i < 12; ++i) {
    cv::circle(tex, cv::Point(rng() % size, rng() % size), size / 8 + rng() % (size / 4), colour(), cv::FILLED,
               cv::LINE_AA);
  }
  cv::GaussianBlur(tex, tex, cv::Size(0, 0), size / 40.0);
  for (int i = 0; i < 60; ++i) {
    const cv::Point p(rng() % size, rng() % size);
    switch (rng() % 4) {
      case 0: cv::circle(tex, p, 4 + rng() % (size / 12), colour(), 1 + rng() % 3, cv::LINE_AA); break;
      case 1: cv::line(tex, p, cv::Point(rng() % size, rng() % size), colour(), 1 + rng() % 3, cv::LINE_AA); break;
      case 2:
        cv::rectangle(tex, p, p + cv::Point(4 + rng() % (size / 10), 4 + rng() % (size / 10)), colour(), cv::FILLED,
                      cv::LINE_AA);
        break;
      default:
        cv::ellipse(tex, p, cv::Size(3 + rng() % (size / 16), 3 + rng() % (size / 16)), rng() % 180, 0, 360, colour(),
                    cv::FILLED, cv::LINE_AA);
    }
  }
  cv::Mat noise(size, size, CV_8UC3);
  cv::randn(noise, cv::Scalar(0, 0, 0), cv::Scalar(12, 12, 12));
  cv::Mat noisy;
  cv::add(tex, noise, noisy, cv::noArray(), CV_8UC3);
  cv::Mat blurred;
  cv::GaussianBlur(noisy, blurred, cv::Size(0, 0), 0.7);
  return blurred;
}

Scene RandomScene(std::mt19937& rng, const PhotoBank* photos, const SceneOptions& o) {
  Scene scene;
  auto new_texture = [&]() {
    if (photos && photos->size() > 0) scene.textures.push_back(CropTexture(rng, photos->Random(rng), 512));
    else scene.textures.push_back(ProceduralTexture(rng, 512));
    return static_cast<int>(scene.textures.size()) - 1;
  };
  const double s = o.room_half_size;
  // Room: floor (y = +s/2), ceiling, four walls; textures repeat a few times.
  const double floor_y = s * 0.5;
  const double rep = Uniform(rng, 1.5, 4.0);
  scene.quads.push_back({{-s, floor_y, -s}, {2 * s, 0, 0}, {0, 0, 2 * s}, new_texture(), rep, rep});
  scene.quads.push_back({{-s, -s, -s}, {2 * s, 0, 0}, {0, 0, 2 * s}, new_texture(), rep, rep});
  for (int wall = 0; wall < 4; ++wall) {
    const double a = wall * M_PI / 2;
    const Eigen::Vector3d n(std::cos(a), 0, std::sin(a)), u(-std::sin(a), 0, std::cos(a));
    scene.quads.push_back({n * s - u * s + Eigen::Vector3d(0, -s, 0), 2 * s * u, Eigen::Vector3d(0, s + floor_y, 0),
                           new_texture(), rep, rep * 0.7});
  }
  const int objects = o.min_objects + static_cast<int>(rng() % (o.max_objects - o.min_objects + 1));
  for (int i = 0; i < objects; ++i) {
    const Eigen::Vector3d centre(Uniform(rng, -0.6 * s, 0.6 * s), Uniform(rng, -0.3 * s, floor_y * 0.9),
                                 Uniform(rng, -0.6 * s, 0.6 * s));
    if (rng() % 3 == 0) {
      // A free plane.
      const Eigen::Matrix3d R = RandomRotation(rng, M_PI);
      const double w = Uniform(rng, 0.5, 3.0), h = Uniform(rng, 0.5, 3.0);
      scene.quads.push_back({centre - R.col(0) * w / 2 - R.col(1) * h / 2, R.col(0) * w, R.col(1) * h, new_texture(), 1, 1});
    } else {
      const Eigen::Vector3d half(Uniform(rng, 0.3, 1.5), Uniform(rng, 0.3, 1.5), Uniform(rng, 0.3, 1.5));
      scene.AddBox(centre, half, RandomRotation(rng, M_PI), new_texture(), 1.0);
    }
  }
  return scene;
}

}  // namespace rgm
