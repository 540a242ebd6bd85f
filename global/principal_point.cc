// A camera's principal point in the global bundle adjustment: how well the
// views pin it, how far freeing it would move it, and the decision to refine
// it or hold it (GlobalBundleOptions::principal_point_max_sigma_deg).
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <memory>
#include <sstream>

#include "global/bundle_internal.h"
#include "util/logging.h"

namespace rgm {
namespace bundle_internal {
namespace {

// Over this many images the system (6 columns an image, dense) is not
// built: their principal points are held, unchecked.
constexpr int kMaxCheckedImages = 300;

// What the adjustment's information says of a camera's principal point.
struct PrincipalPointInformation {
  double sigma_px = std::numeric_limits<double>::infinity();  // the larger axis of its standard deviation
  Eigen::Vector2d step = Eigen::Vector2d::Zero();  // the Gauss-Newton step with it free, from where the solve left it
};

// The cameras' side of the system: 6 columns per image (angle-axis,
// centre), then each camera's free intrinsics (those the full solve
// refines, and the principal point).
struct Columns {
  std::map<int64_t, int> image_col, camera_col;
  std::map<int64_t, std::vector<int>> free_of;  // camera -> its free parameter indices
  int count = 0;
};

Columns LayOutColumns(const Parameters& P, const std::set<int64_t>& images, const std::map<int64_t, int>& images_of) {
  Columns c;
  for (int64_t id : images) c.image_col[id] = c.count, c.count += 6;
  for (const auto& [camera_id, n] : images_of) {
    const int size = static_cast<int>(P.intrinsics.at(camera_id).size());
    const std::vector<int> held = HeldIntrinsics(P.model_of.at(camera_id), size, n < 2, true);
    std::vector<int>& f = c.free_of[camera_id];
    for (int k = 0; k < size; ++k) {
      if (std::find(held.begin(), held.end(), k) == held.end()) f.push_back(k);
    }
    c.camera_col[camera_id] = c.count;
    c.count += static_cast<int>(f.size());
  }
  return c;
}

// The reduced (Schur complement) system over the cameras' columns, and the
// residuals' weighted squares and degrees of freedom.
struct ReducedSystem {
  Eigen::MatrixXd S;
  Eigen::VectorXd g;  // the gradient, points eliminated
  double weighted_sq = 0;
  int64_t rows = 0, point_dof = 0;
};

// One track's rows, weighted as the Huber loss weighs them, its point
// eliminated, added to `sys` (nothing where its rays do not pin the point).
void AddTrack(const GlobalBundleOptions& o, const Parameters& P, const Columns& cols, const BundleTrack& t,
              ReducedSystem* sys) {
  const int m = static_cast<int>(t.observations.size());
  std::vector<int> local;  // global column of each local one: its images' poses, their cameras' intrinsics
  std::map<int, int> local_of;
  auto local_index = [&](int col) {
    const auto [it, added] = local_of.emplace(col, static_cast<int>(local.size()));
    if (added) local.push_back(col);
    return it->second;
  };
  Eigen::MatrixXd Jc = Eigen::MatrixXd::Zero(2 * m, 6 * m + 16 * m);
  Eigen::MatrixXd Jx(2 * m, 3);
  Eigen::VectorXd r = Eigen::VectorXd::Zero(2 * m);
  double jr[6], jc[6], jx[6], ji[16], res[2];
  double weighted_sq = 0;
  int64_t rows = 0;
  for (int k = 0; k < m; ++k) {
    const auto& [image_id, point] = t.observations[k];
    const int64_t camera_id = P.camera_of.at(image_id);
    const std::vector<double>& params = P.intrinsics.at(camera_id);
    const int size = static_cast<int>(params.size());
    std::unique_ptr<ceres::CostFunction> cost(MakeResidual(P.model_of.at(camera_id), P.observed.at(Key(image_id, point))));
    const double* blocks[4] = {P.angle_axis.at(image_id).data(), P.centre.at(image_id).data(), t.point.data(),
                               params.data()};
    double* jacobians[4] = {jr, jc, jx, ji};
    if (!cost->Evaluate(blocks, res, jacobians)) continue;
    const double sq = res[0] * res[0] + res[1] * res[1];
    const double delta = o.loss_scale_px;
    const double w = sq <= delta * delta ? 1.0 : delta / std::sqrt(sq);  // Huber's weight
    const double sw = std::sqrt(w);
    weighted_sq += w * sq;
    rows += 2;
    const int pose = local_index(cols.image_col.at(image_id));
    for (int j = 1; j < 6; ++j) local_index(cols.image_col.at(image_id) + j);
    const std::vector<int>& f = cols.free_of.at(camera_id);
    for (int row = 0; row < 2; ++row) {
      r(2 * k + row) = sw * res[row];
      for (int j = 0; j < 3; ++j) {
        Jc(2 * k + row, pose + j) = sw * jr[row * 3 + j];
        Jc(2 * k + row, pose + 3 + j) = sw * jc[row * 3 + j];
        Jx(2 * k + row, j) = sw * jx[row * 3 + j];
      }
      for (size_t j = 0; j < f.size(); ++j) {
        Jc(2 * k + row, local_index(cols.camera_col.at(camera_id) + static_cast<int>(j))) = sw * ji[row * size + f[j]];
      }
    }
  }
  sys->weighted_sq += weighted_sq;
  sys->rows += rows;
  const int K = static_cast<int>(local.size());
  const Eigen::MatrixXd J = Jc.leftCols(K);
  const Eigen::Matrix3d Hxx = Jx.transpose() * Jx;
  Eigen::LDLT<Eigen::Matrix3d> ldlt(Hxx);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || Hxx.determinant() <= 1e-12 * std::pow(Hxx.trace(), 3)) {
    return;  // a point its rays do not pin: no information on the cameras
  }
  sys->point_dof += 3;
  const Eigen::MatrixXd Hxc = Jx.transpose() * J;
  const Eigen::MatrixXd local_S = J.transpose() * J - Hxc.transpose() * ldlt.solve(Hxc);
  const Eigen::VectorXd local_g = J.transpose() * r - Hxc.transpose() * ldlt.solve(Jx.transpose() * r);
  for (int a = 0; a < K; ++a) {
    sys->g(local[a]) += local_g(a);
    for (int b = 0; b < K; ++b) sys->S(local[a], local[b]) += local_S(a, b);
  }
}

// The columns left once the gauge is fixed: the first image's pose, and one
// coordinate of the centre farthest from it (the scale); -1 for the fixed.
std::vector<int> ReducedColumns(const Parameters& P, const std::set<int64_t>& images, const Columns& cols) {
  const int64_t first = *images.begin();
  int64_t far = first;
  double far_distance = -1;
  for (int64_t id : images) {
    const double d = (P.centre.at(id) - P.centre.at(first)).norm();
    if (d > far_distance) far_distance = d, far = id;
  }
  int axis = 0;
  (P.centre.at(far) - P.centre.at(first)).cwiseAbs().maxCoeff(&axis);
  std::vector<int> reduced_of(cols.count, 0);
  for (int j = 0; j < 6; ++j) reduced_of[cols.image_col.at(first) + j] = -1;
  reduced_of[cols.image_col.at(far) + 3 + axis] = -1;
  int n = 0;
  for (int& c : reduced_of) c = c < 0 ? -1 : n++;
  return reduced_of;
}

// For each camera seen by two or more of the tracks' images that no earlier
// adjustment of the run decided on (options.principal_point_decided), from the
// Gauss-Newton system of the full problem at its current solution (every
// intrinsic the full solve refines, and the principal point, free): the
// residuals' rows weighted as the Huber loss weighs them, the points
// eliminated (Schur complement), the gauge fixed by the first image's pose
// and one coordinate of the centre farthest from it; the covariance scaled
// by the weighted residuals' variance. Where the solve held the principal
// point its gradient is what the step follows (the other parameters at
// their optimum), so the step is what freeing it would do. Infinite sigma
// where the system is singular or over kMaxCheckedImages images are seen.
std::map<int64_t, PrincipalPointInformation> PrincipalPointSigmas(const GlobalBundleOptions& o, const Parameters& P,
                                                                  const std::vector<BundleTrack>& tracks) {
  std::map<int64_t, int> images_of;  // camera -> images seen
  std::set<int64_t> images;
  for (const BundleTrack& t : tracks) {
    for (const auto& [image_id, point] : t.observations) images.insert(image_id);
  }
  for (int64_t id : images) ++images_of[P.camera_of.at(id)];
  std::map<int64_t, PrincipalPointInformation> sigma;
  for (const auto& [camera_id, n] : images_of) {
    if (n >= 2 && !o.principal_point_decided.count(camera_id)) sigma[camera_id] = PrincipalPointInformation();
  }
  if (sigma.empty() || images.size() < 2 || static_cast<int>(images.size()) > kMaxCheckedImages) return sigma;
  const Columns cols = LayOutColumns(P, images, images_of);
  ReducedSystem sys;
  sys.S = Eigen::MatrixXd::Zero(cols.count, cols.count);
  sys.g = Eigen::VectorXd::Zero(cols.count);
  for (const BundleTrack& t : tracks) AddTrack(o, P, cols, t, &sys);
  const std::vector<int> reduced_of = ReducedColumns(P, images, cols);
  const int n = *std::max_element(reduced_of.begin(), reduced_of.end()) + 1;
  Eigen::MatrixXd R(n, n);
  Eigen::VectorXd gr(n);
  for (int a = 0; a < cols.count; ++a) {
    if (reduced_of[a] < 0) continue;
    gr(reduced_of[a]) = sys.g(a);
    for (int b = 0; b < cols.count; ++b) {
      if (reduced_of[b] >= 0) R(reduced_of[a], reduced_of[b]) = sys.S(a, b);
    }
  }
  const int64_t dof = sys.rows - sys.point_dof - n;
  if (dof <= 0) return sigma;
  const double variance = sys.weighted_sq / static_cast<double>(dof);
  Eigen::LDLT<Eigen::MatrixXd> ldlt(R);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return sigma;
  const Eigen::VectorXd step = -ldlt.solve(gr);
  for (auto& [camera_id, info] : sigma) {
    const CameraParamLayout l = ParamLayoutOf(P.model_of.at(camera_id));
    const std::vector<int>& f = cols.free_of.at(camera_id);
    const auto column = [&](int param) {
      return reduced_of[cols.camera_col.at(camera_id) + static_cast<int>(std::find(f.begin(), f.end(), param) - f.begin())];
    };
    const int cx = column(l.cx), cy = column(l.cy);
    Eigen::MatrixXd E = Eigen::MatrixXd::Zero(n, 2);
    E(cx, 0) = 1;
    E(cy, 1) = 1;
    const Eigen::MatrixXd X = ldlt.solve(E);
    Eigen::Matrix2d C;
    C << X(cx, 0), X(cx, 1), X(cy, 0), X(cy, 1);
    C *= variance;
    const double largest = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(0.5 * (C + C.transpose())).eigenvalues()(1);
    if (std::isfinite(largest) && largest >= 0) info.sigma_px = std::sqrt(largest);
    info.step = Eigen::Vector2d(step(cx), step(cy));
  }
  return sigma;
}

// A camera's mean focal length.
double FocalOf(const Parameters& P, int64_t camera_id) {
  const CameraParamLayout l = ParamLayoutOf(P.model_of.at(camera_id));
  return 0.5 * (P.intrinsics.at(camera_id)[l.fx] + P.intrinsics.at(camera_id)[l.fy]);
}
double AngleDeg(double pixels, double focal) {
  return focal > 0 ? std::atan2(pixels, focal) * 180.0 / M_PI : std::numeric_limits<double>::infinity();
}

}  // namespace

Eigen::Vector2d PrincipalPointOf(const Parameters& P, int64_t camera_id) {
  const CameraParamLayout l = ParamLayoutOf(P.model_of.at(camera_id));
  return Eigen::Vector2d(P.intrinsics.at(camera_id)[l.cx], P.intrinsics.at(camera_id)[l.cy]);
}

// After the rounds: the principal point of each camera no earlier adjustment
// decided on (options.principal_point_decided), checked
// (PrincipalPointSigmas). One the adjustment pins and whose Gauss-Newton
// step moves it at least options.principal_point_min_shift_deg and at most
// principal_point_max_shift_deg is refined, in one more solve with those
// refined before; one pinned that would move less, or farther, is held (both
// decided); one not pinned is held, undecided. Each
// checked camera entered in the report.
void DecidePrincipalPoints(const GlobalBundleOptions& o, const std::set<int64_t>& free_before, Parameters* P,
                           std::vector<BundleTrack>* tracks, GlobalBundleReport* rep) {
  std::set<int64_t> free = free_before;
  for (const auto& [camera_id, info] : PrincipalPointSigmas(o, *P, *tracks)) {
    GlobalBundleReport::PrincipalPoint& pp = rep->principal_points[camera_id];
    const double focal = FocalOf(*P, camera_id);
    pp.sigma_px = info.sigma_px;
    pp.sigma_deg = AngleDeg(info.sigma_px, focal);
    pp.shift_deg = AngleDeg(info.step.norm(), focal);
    pp.before = pp.after = PrincipalPointOf(*P, camera_id);
    pp.decided = pp.sigma_deg < o.principal_point_max_sigma_deg;
    pp.refined = pp.decided && pp.shift_deg >= o.principal_point_min_shift_deg &&
                 pp.shift_deg <= o.principal_point_max_shift_deg;
    if (pp.refined) free.insert(camera_id);
  }
  if (free.size() > free_before.size()) Solve(o, true, true, P, tracks, free);
}

void LogPrincipalPointsRefinedInRounds(const Parameters& P, const std::map<int64_t, Eigen::Vector2d>& principal_point_at_start) {
  for (const auto& [camera_id, start] : principal_point_at_start) {
    const Eigen::Vector2d now = PrincipalPointOf(P, camera_id);
    std::ostringstream line;
    line << std::fixed << std::setprecision(2) << "  camera " << camera_id << ": principal point refined (as decided "
         << "earlier in the run), (" << start.x() << ", " << start.y() << ") -> (" << now.x() << ", " << now.y() << ")";
    LOG_INFO << line.str();
  }
}

void NotePrincipalPoints(const GlobalBundleOptions& o, const Parameters& P, GlobalBundleReport* report) {
  GlobalBundleReport& rep = *report;
  for (auto& [camera_id, pp] : rep.principal_points) {
    pp.after = PrincipalPointOf(P, camera_id);
    std::ostringstream line;
    line << std::fixed << std::setprecision(2) << "  camera " << camera_id << ": principal point ";
    if (pp.refined) {
      line << "refined, (" << pp.before.x() << ", " << pp.before.y() << ") -> (" << pp.after.x() << ", "
           << pp.after.y() << ")";
    } else {
      line << "held at (" << pp.before.x() << ", " << pp.before.y() << ")";
    }
    if (std::isfinite(pp.sigma_px)) {
      line << ": pinned to " << pp.sigma_deg << " deg (" << pp.sigma_px << " px; refined under "
           << o.principal_point_max_sigma_deg << ")";
    } else {
      line << ": not checked (a singular system, or over " << kMaxCheckedImages << " images)";
    }
    if (pp.decided) {
      line << ", free it would move " << pp.shift_deg << " deg (refined from " << o.principal_point_min_shift_deg
           << " to " << o.principal_point_max_shift_deg << ")";
      if (pp.shift_deg > o.principal_point_max_shift_deg) {
        line << ": farther than a lens puts it, the views trading it against something else (a common pitch, the "
                "focal length), so held";
      }
    }
    LOG_INFO << line.str();
  }
}

}  // namespace bundle_internal
}  // namespace rgm
