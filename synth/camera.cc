#include "synth/camera.h"

namespace rgm {

Eigen::Matrix3d PinholeCamera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

bool PinholeCamera::Project(const Eigen::Vector3d& world, Eigen::Vector2d* pixel, double* depth) const {
  const Eigen::Vector3d c = R * world + t;
  if (depth) *depth = c.z();
  if (c.z() <= 1e-9) return false;
  *pixel = Eigen::Vector2d(fx * c.x() / c.z() + cx, fy * c.y() / c.z() + cy);
  return true;
}

Eigen::Vector3d PinholeCamera::Unproject(const Eigen::Vector2d& pixel, double depth) const {
  const Eigen::Vector3d c((pixel.x() - cx) / fx * depth, (pixel.y() - cy) / fy * depth, depth);
  return R.transpose() * (c - t);
}

PinholeCamera PinholeCamera::LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target, double roll,
                                    int width, int height, double focal) {
  const Eigen::Vector3d z = (target - centre).normalized();
  Eigen::Vector3d up(0, -1, 0);
  if (std::abs(z.dot(up)) > 0.99) up = Eigen::Vector3d(0, 0, 1);
  const Eigen::Vector3d x = up.cross(z).normalized() * -1.0;  // image x to the right
  const Eigen::Vector3d y = z.cross(x).normalized();           // image y downwards
  Eigen::Matrix3d world_from_cam;
  world_from_cam.col(0) = x;
  world_from_cam.col(1) = y;
  world_from_cam.col(2) = z;
  const Eigen::Matrix3d rollm = Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  PinholeCamera cam;
  cam.width = width;
  cam.height = height;
  cam.fx = cam.fy = focal;
  cam.cx = (width - 1) / 2.0;
  cam.cy = (height - 1) / 2.0;
  cam.R = rollm * world_from_cam.transpose();
  cam.t = -cam.R * centre;
  return cam;
}

}  // namespace rgm
