#include "db/camera_models.h"

#include <Eigen/LU>
#include <cmath>
#include <sstream>

#include "util/logging.h"

namespace rgm {
namespace {

// Distortion of normalised coordinates (u, v) -> (du, dv) for the polynomial
// models, following COLMAP's parameter order.
void Distortion(CameraModelId id, const double* extra, double u, double v, double* du, double* dv) {
  const double u2 = u * u, v2 = v * v, uv = u * v, r2 = u2 + v2;
  switch (id) {
    case CameraModelId::kSimpleRadial: {
      const double radial = extra[0] * r2;
      *du = u * radial;
      *dv = v * radial;
      return;
    }
    case CameraModelId::kRadial: {
      const double radial = extra[0] * r2 + extra[1] * r2 * r2;
      *du = u * radial;
      *dv = v * radial;
      return;
    }
    case CameraModelId::kOpenCV: {
      const double k1 = extra[0], k2 = extra[1], p1 = extra[2], p2 = extra[3];
      const double radial = k1 * r2 + k2 * r2 * r2;
      *du = u * radial + 2 * p1 * uv + p2 * (r2 + 2 * u2);
      *dv = v * radial + 2 * p2 * uv + p1 * (r2 + 2 * v2);
      return;
    }
    case CameraModelId::kFullOpenCV: {
      const double k1 = extra[0], k2 = extra[1], p1 = extra[2], p2 = extra[3], k3 = extra[4], k4 = extra[5],
                   k5 = extra[6], k6 = extra[7];
      const double r4 = r2 * r2, r6 = r4 * r2;
      const double radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6);
      *du = u * radial + 2 * p1 * uv + p2 * (r2 + 2 * u2) - u;
      *dv = v * radial + 2 * p2 * uv + p1 * (r2 + 2 * v2) - v;
      return;
    }
    case CameraModelId::kOpenCVFisheye:
    case CameraModelId::kSimpleRadialFisheye:
    case CameraModelId::kRadialFisheye:
    case CameraModelId::kThinPrismFisheye: {
      const double r = std::sqrt(r2);
      if (r < 1e-12) {
        *du = *dv = 0;
        return;
      }
      const double theta = std::atan(r), t2 = theta * theta, t4 = t2 * t2;
      double thetad;
      if (id == CameraModelId::kSimpleRadialFisheye) {
        thetad = theta * (1 + extra[0] * t2);
      } else if (id == CameraModelId::kRadialFisheye) {
        thetad = theta * (1 + extra[0] * t2 + extra[1] * t4);
      } else {
        thetad = theta * (1 + extra[0] * t2 + extra[1] * t4 + extra[2] * t4 * t2 + extra[3] * t4 * t4);
      }
      double uu = u * thetad / r, vv = v * thetad / r;
      if (id == CameraModelId::kThinPrismFisheye) {
        // Equidistant projection first, then the thin-prism polynomial:
        // params k1, k2, p1, p2, k3, k4, sx1, sy1.
        const double k1 = extra[0], k2 = extra[1], p1 = extra[2], p2 = extra[3], k3 = extra[4], k4 = extra[5],
                     sx1 = extra[6], sy1 = extra[7];
        uu = u * theta / r;
        vv = v * theta / r;
        const double q2 = uu * uu + vv * vv, q4 = q2 * q2;
        const double radial = k1 * q2 + k2 * q4 + k3 * q4 * q2 + k4 * q4 * q4;
        const double eu = uu * radial + 2 * p1 * uu * vv + p2 * (q2 + 2 * uu * uu) + sx1 * q2;
        const double ev = vv * radial + 2 * p2 * uu * vv + p1 * (q2 + 2 * vv * vv) + sy1 * q2;
        uu += eu;
        vv += ev;
      }
      *du = uu - u;
      *dv = vv - v;
      return;
    }
    case CameraModelId::kFOV: {
      const double omega = extra[0];
      const double r = std::sqrt(r2);
      double factor;
      if (omega < 1e-8 || r < 1e-8) {
        factor = 1.0;
      } else {
        factor = std::atan(r * 2 * std::tan(omega / 2)) / (r * omega);
      }
      *du = u * factor - u;
      *dv = v * factor - v;
      return;
    }
    default:
      *du = *dv = 0;
  }
}

}  // namespace

CameraParamLayout ParamLayoutOf(int model_id) {
  switch (static_cast<CameraModelId>(model_id)) {
    case CameraModelId::kSimplePinhole:
    case CameraModelId::kSimpleRadial:
    case CameraModelId::kRadial:
    case CameraModelId::kSimpleRadialFisheye:
    case CameraModelId::kRadialFisheye:
      return {0, 0, 1, 2, 3};
    default:
      return {0, 1, 2, 3, 4};
  }
}

const std::vector<CameraModelInfo>& CameraModels() {
  static const std::vector<CameraModelInfo> models = {
      {CameraModelId::kSimplePinhole, "SIMPLE_PINHOLE", 3, "f, cx, cy"},
      {CameraModelId::kPinhole, "PINHOLE", 4, "fx, fy, cx, cy"},
      {CameraModelId::kSimpleRadial, "SIMPLE_RADIAL", 4, "f, cx, cy, k"},
      {CameraModelId::kRadial, "RADIAL", 5, "f, cx, cy, k1, k2"},
      {CameraModelId::kOpenCV, "OPENCV", 8, "fx, fy, cx, cy, k1, k2, p1, p2"},
      {CameraModelId::kOpenCVFisheye, "OPENCV_FISHEYE", 8, "fx, fy, cx, cy, k1, k2, k3, k4"},
      {CameraModelId::kFullOpenCV, "FULL_OPENCV", 12, "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6"},
      {CameraModelId::kFOV, "FOV", 5, "fx, fy, cx, cy, omega"},
      {CameraModelId::kSimpleRadialFisheye, "SIMPLE_RADIAL_FISHEYE", 4, "f, cx, cy, k"},
      {CameraModelId::kRadialFisheye, "RADIAL_FISHEYE", 5, "f, cx, cy, k1, k2"},
      {CameraModelId::kThinPrismFisheye, "THIN_PRISM_FISHEYE", 12, "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1"},
  };
  return models;
}

const CameraModelInfo& CameraModelByName(const std::string& name) {
  for (const auto& m : CameraModels()) {
    if (name == m.name) return m;
  }
  std::ostringstream names;
  for (const auto& m : CameraModels()) names << " " << m.name;
  RGM_USER_ERROR << "unknown camera model '" << name << "' (one of:" << names.str() << ")";
}

const CameraModelInfo& CameraModelById(int id) {
  for (const auto& m : CameraModels()) {
    if (static_cast<int>(m.id) == id) return m;
  }
  RGM_USER_ERROR << "unknown camera model id " << id;
}

double Camera::MeanFocalLength() const {
  const CameraParamLayout l = ParamLayoutOf(model_id);
  return 0.5 * (params.at(l.fx) + params.at(l.fy));
}

void Camera::SetFocalLength(double f) {
  const CameraParamLayout l = ParamLayoutOf(model_id);
  params.at(l.fx) = f;
  params.at(l.fy) = f;
}

Eigen::Matrix3d Camera::CalibrationMatrix() const {
  const CameraParamLayout l = ParamLayoutOf(model_id);
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = params.at(l.fx);
  K(1, 1) = params.at(l.fy);
  K(0, 2) = params.at(l.cx);
  K(1, 2) = params.at(l.cy);
  return K;
}

Eigen::Vector2d Camera::WorldToImage(const Eigen::Vector2d& world) const {
  const auto id = static_cast<CameraModelId>(model_id);
  const CameraParamLayout l = ParamLayoutOf(model_id);
  double du = 0, dv = 0;
  if (static_cast<int>(params.size()) > l.extra) Distortion(id, params.data() + l.extra, world.x(), world.y(), &du, &dv);
  return {params[l.fx] * (world.x() + du) + params[l.cx], params[l.fy] * (world.y() + dv) + params[l.cy]};
}

Eigen::Vector2d Camera::ImageToWorld(const Eigen::Vector2d& image) const {
  const auto id = static_cast<CameraModelId>(model_id);
  const CameraParamLayout l = ParamLayoutOf(model_id);
  const Eigen::Vector2d distorted((image.x() - params[l.cx]) / params[l.fx], (image.y() - params[l.cy]) / params[l.fy]);
  if (id == CameraModelId::kSimplePinhole || id == CameraModelId::kPinhole) return distorted;
  // Newton iterations on x + d(x) = distorted, numeric Jacobian (as COLMAP).
  Eigen::Vector2d x = distorted;
  const double* extra = params.data() + l.extra;
  for (int it = 0; it < 100; ++it) {
    double du, dv;
    Distortion(id, extra, x.x(), x.y(), &du, &dv);
    const Eigen::Vector2d residual = x + Eigen::Vector2d(du, dv) - distorted;
    if (residual.squaredNorm() < 1e-20) break;
    const double eps = 1e-9 * std::max(1.0, x.norm());
    Eigen::Matrix2d J;
    for (int k = 0; k < 2; ++k) {
      Eigen::Vector2d xp = x;
      xp[k] += eps;
      double dup, dvp;
      Distortion(id, extra, xp.x(), xp.y(), &dup, &dvp);
      J.col(k) = (xp + Eigen::Vector2d(dup, dvp) - x - Eigen::Vector2d(du, dv)) / eps;
    }
    x -= J.lu().solve(residual);
  }
  return x;
}

Camera MakeCamera(int model_id, int64_t width, int64_t height, double focal_length) {
  const CameraModelInfo& info = CameraModelById(model_id);
  Camera camera;
  camera.model_id = model_id;
  camera.width = width;
  camera.height = height;
  camera.params.assign(info.num_params, 0.0);
  const CameraParamLayout l = ParamLayoutOf(static_cast<int>(info.id));
  camera.params[l.fx] = focal_length;
  camera.params[l.fy] = focal_length;
  camera.params[l.cx] = width / 2.0;
  camera.params[l.cy] = height / 2.0;
  if (info.id == CameraModelId::kFOV) camera.params[4] = 1e-2;
  return camera;
}

std::vector<double> ParseCameraParams(const std::string& text, int model_id) {
  const CameraModelInfo& info = CameraModelById(model_id);
  std::vector<double> params;
  std::stringstream s(text);
  std::string item;
  while (std::getline(s, item, ',')) {
    try {
      params.push_back(std::stod(item));
    } catch (const std::exception&) {
      RGM_USER_ERROR << "camera parameter '" << item << "' is not a number";
    }
  }
  if (static_cast<int>(params.size()) != info.num_params) {
    RGM_USER_ERROR << "camera model " << info.name << " takes " << info.num_params << " parameters (" << info.params_info
                   << "), got " << params.size();
  }
  return params;
}

}  // namespace rgm
