#include "sfm/absolute_pose.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/calib3d.hpp>

#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

// Pixel residual of a point seen by a camera of focal length fk[0] and one
// radial term fk[1], its principal point subtracted from the observation.
struct PoseResidual {
  PoseResidual(const Eigen::Vector2d& observed, const Eigen::Vector3d& X) : observed(observed), X(X) {}
  template <typename T>
  bool operator()(const T* aa, const T* t, const T* fk, T* r) const {
    const T x[3] = {T(X.x()), T(X.y()), T(X.z())};
    T p[3];
    ceres::AngleAxisRotatePoint(aa, x, p);
    p[0] += t[0], p[1] += t[1], p[2] += t[2];
    const T u = p[0] / p[2], v = p[1] / p[2];
    const T d = fk[1] * (u * u + v * v);
    r[0] = fk[0] * (u + u * d) - T(observed.x());
    r[1] = fk[0] * (v + v * d) - T(observed.y());
    return true;
  }
  Eigen::Vector2d observed;
  Eigen::Vector3d X;
};

// What the estimator works in: a known camera's observations undistorted and
// scaled by its focal length (so residuals stay in pixels, k held at 0); an
// unknown one's relative to the principal point, f and k free.
struct Frame {
  std::vector<Eigen::Vector2d> observed;
};

// The index of the first radial term of a model, -1 if none.
int RadialIndex(int model_id) {
  switch (static_cast<CameraModelId>(model_id)) {
    case CameraModelId::kSimpleRadial:
    case CameraModelId::kRadial:
    case CameraModelId::kSimpleRadialFisheye:
    case CameraModelId::kRadialFisheye: return 3;
    case CameraModelId::kOpenCV:
    case CameraModelId::kFullOpenCV:
    case CameraModelId::kOpenCVFisheye: return 4;
    default: return -1;
  }
}

Eigen::Vector2d PrincipalPoint(const Camera& camera) {
  const Eigen::Matrix3d K = camera.CalibrationMatrix();
  return {K(0, 2), K(1, 2)};
}

struct Hypothesis {
  Eigen::Vector3d aa = Eigen::Vector3d::Zero(), t = Eigen::Vector3d::Zero();
  int inliers = 0;
};

// OpenCV's P3P RANSAC on the plane of focal length f (observations / f).
Hypothesis Ransac(const Frame& frame, const std::vector<Eigen::Vector3d>& X, double f, double max_error_px,
                  int trials, double confidence) {
  Hypothesis h;
  const int n = static_cast<int>(X.size());
  if (n < 4) return h;
  cv::Mat object(n, 3, CV_64F), image(n, 2, CV_64F);
  for (int i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) object.at<double>(i, c) = X[i][c];
    image.at<double>(i, 0) = frame.observed[i].x() / f;
    image.at<double>(i, 1) = frame.observed[i].y() / f;
  }
  cv::Mat rvec, tvec, inliers;
  const bool ok = cv::solvePnPRansac(object, image, cv::Mat::eye(3, 3, CV_64F), cv::noArray(), rvec, tvec, false,
                                     trials, static_cast<float>(max_error_px / f), confidence, inliers,
                                     cv::SOLVEPNP_AP3P);
  if (!ok || inliers.empty()) return h;
  for (int c = 0; c < 3; ++c) {
    h.aa[c] = rvec.at<double>(c);
    h.t[c] = tvec.at<double>(c);
  }
  h.inliers = inliers.rows;
  return h;
}

// Pixel errors of every correspondence (infinite behind the camera).
std::vector<double> Errors(const Frame& frame, const std::vector<Eigen::Vector3d>& X, const Hypothesis& h,
                           double f, double k) {
  std::vector<double> e(X.size());
  const double fk[2] = {f, k};
  for (size_t i = 0; i < X.size(); ++i) {
    double p[3];
    const double x[3] = {X[i].x(), X[i].y(), X[i].z()};
    ceres::AngleAxisRotatePoint(h.aa.data(), x, p);
    if (p[2] + h.t[2] <= 1e-9) {
      e[i] = std::numeric_limits<double>::infinity();
      continue;
    }
    double r[2];
    PoseResidual(frame.observed[i], X[i])(h.aa.data(), h.t.data(), fk, r);
    e[i] = std::hypot(r[0], r[1]);
  }
  return e;
}

// The pose (and f, k where free) refined on the inliers of h.
void Refine(const Frame& frame, const std::vector<Eigen::Vector3d>& X, double max_error_px, bool intrinsics,
            bool radial, Hypothesis* h, double* f, double* k) {
  const std::vector<double> e = Errors(frame, X, *h, *f, *k);
  ceres::Problem problem;
  double fk[2] = {*f, *k};
  ceres::LossFunction* loss = new ceres::CauchyLoss(1.0);
  int used = 0;
  for (size_t i = 0; i < X.size(); ++i) {
    if (!(e[i] < max_error_px)) continue;
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PoseResidual, 2, 3, 3, 2>(new PoseResidual(frame.observed[i], X[i])),
                             loss, h->aa.data(), h->t.data(), fk);
    ++used;
  }
  if (used < 6) return;
  if (!intrinsics) {
    problem.SetParameterBlockConstant(fk);
  } else if (!radial) {
    problem.SetManifold(fk, new ceres::SubsetManifold(2, {1}));
  }
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = 100;
  so.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  if (intrinsics && (fk[0] <= 0 || !std::isfinite(fk[0]) || std::abs(fk[1]) > 1.0)) return;  // diverged: keep the start
  *f = fk[0];
  *k = fk[1];
}

}  // namespace

void AbsolutePoseOptions::Check() const {
  CheckOption(max_error_px > 0, "Localize.max_error", max_error_px, "must be positive");
  CheckOption(min_inliers >= 4, "Localize.min_inliers", min_inliers, "must be at least 4");
  CheckOption(max_trials > 0, "Localize.max_trials", max_trials, "must be positive");
  CheckOption(confidence > 0 && confidence < 1, "Localize.confidence", confidence, "must be in (0, 1)");
  CheckOption(min_focal_factor > 0 && max_focal_factor > min_focal_factor, "Localize.max_focal_factor",
              max_focal_factor, "must exceed --Localize.min_focal_factor, itself positive");
  CheckOption(focal_steps >= 2, "Localize.focal_steps", focal_steps, "must be at least 2");
}

AbsolutePose EstimateAbsolutePose(const std::vector<Eigen::Vector2d>& points2D,
                                  const std::vector<Eigen::Vector3d>& points3D, const Camera& camera, bool focal_known,
                                  const AbsolutePoseOptions& o) {
  RGM_CHECK(points2D.size() == points3D.size());
  AbsolutePose out;
  out.camera = camera;
  out.correspondences = static_cast<int>(points2D.size());
  if (out.correspondences < o.min_inliers) {
    out.why = std::to_string(out.correspondences) + " correspondences with the model's points, fewer than the " +
              std::to_string(o.min_inliers) + " inliers needed (--Localize.min_inliers)";
    return out;
  }
  Frame frame;
  const Eigen::Vector2d pp = PrincipalPoint(camera);
  const int radial_index = RadialIndex(camera.model_id);
  double f = camera.MeanFocalLength(), k = 0;
  Hypothesis best;
  if (focal_known) {
    for (const auto& p : points2D) frame.observed.push_back(camera.ImageToWorld(p) * f);
    best = Ransac(frame, points3D, f, o.max_error_px, o.max_trials, o.confidence);
  } else {
    for (const auto& p : points2D) frame.observed.push_back(p - pp);
    const double side = static_cast<double>(std::max(camera.width, camera.height));
    double best_f = f;
    for (int s = 0; s < o.focal_steps; ++s) {
      const double factor =
          o.min_focal_factor * std::pow(o.max_focal_factor / o.min_focal_factor, s / (o.focal_steps - 1.0));
      const Hypothesis h = Ransac(frame, points3D, factor * side, o.max_error_px, std::min(o.max_trials, 2000), 0.999);
      if (h.inliers > best.inliers) {
        best = h;
        best_f = factor * side;
      }
    }
    f = best_f;
    if (best.inliers >= o.min_inliers) {
      Refine(frame, points3D, o.max_error_px, true, radial_index >= 0, &best, &f, &k);
      // Again at the refined focal length: the grid's step is coarse.
      const Hypothesis again = Ransac(frame, points3D, f, o.max_error_px, o.max_trials, o.confidence);
      if (again.inliers > 0) best = again;
    }
  }
  if (best.inliers < o.min_inliers) {
    out.why = "RANSAC found " + std::to_string(best.inliers) + " inliers among " +
              std::to_string(out.correspondences) + " correspondences, fewer than " + std::to_string(o.min_inliers) +
              " (--Localize.min_inliers)";
    return out;
  }
  // Twice: the second pass on the inliers of the refined pose.
  for (int pass = 0; pass < 2; ++pass) Refine(frame, points3D, o.max_error_px, !focal_known, radial_index >= 0, &best, &f, &k);
  const std::vector<double> e = Errors(frame, points3D, best, f, k);
  out.inlier_mask.assign(e.size(), 0);
  double sum = 0;
  for (size_t i = 0; i < e.size(); ++i) {
    if (!(e[i] < o.max_error_px)) continue;
    out.inlier_mask[i] = 1;
    ++out.inliers;
    sum += e[i];
  }
  if (out.inliers < o.min_inliers) {
    out.why = "the refined pose keeps " + std::to_string(out.inliers) + " inliers, fewer than " +
              std::to_string(o.min_inliers) + " (--Localize.min_inliers)";
    return out;
  }
  out.mean_error_px = sum / out.inliers;
  const double angle = best.aa.norm();
  const Eigen::Matrix3d R = angle < 1e-12 ? Eigen::Matrix3d::Identity()
                                          : Eigen::AngleAxisd(angle, best.aa / angle).toRotationMatrix();
  const Eigen::Quaterniond q(R);
  out.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
  out.tvec = best.t;
  if (!focal_known) {
    out.camera.SetFocalLength(f);
    if (radial_index >= 0) out.camera.params[radial_index] = k;
  }
  out.posed = true;
  return out;
}

}  // namespace rgm
