// A pinhole camera for the renderer: intrinsics K and the pose
// cam_from_world (x_cam = R x_world + t). Pixel (i, j) has its centre at
// (x, y) = (j, i), the network's convention; ToColmap() adds 0.5.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace rgm {

struct PinholeCamera {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // cam_from_world rotation
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // cam_from_world translation

  Eigen::Matrix3d K() const;
  Eigen::Vector3d Center() const { return -R.transpose() * t; }
  // World point -> pixel; returns false behind the camera.
  bool Project(const Eigen::Vector3d& world, Eigen::Vector2d* pixel, double* depth = nullptr) const;
  // Pixel and depth (camera z) -> world point.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& pixel, double depth) const;

  // A camera at `centre` looking at `target`, with `roll` radians about the
  // optical axis (world up is -y, as image rows grow downwards).
  static PinholeCamera LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target, double roll, int width,
                              int height, double focal);
};

}  // namespace rgm
