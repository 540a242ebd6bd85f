#include "global/view_graph_calibration.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <set>
#include <thread>

#include "global/solve.h"
#include "sfm/metrics.h"
#include "sfm/relative_pose.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/timer.h"

namespace rgm {
namespace {

// The Sampson distance in pixels of one correspondence (offsets from the
// principal points, undistorted) under F = K2^-T [t]x R K1^-1. The
// translation lives on a chart around its start t0: t = normalise(t0 + a b1 +
// b b2), free of the poles an angle parametrisation would have.
struct SampsonCost {
  Eigen::Vector2d u1, u2;
  Eigen::Vector3d t0, b1, b2;

  template <typename T>
  bool operator()(const T* f1, const T* f2, const T* rotation, const T* chart, T* residual) const {
    T t[3];
    for (int k = 0; k < 3; ++k) t[k] = T(t0[k]) + chart[0] * T(b1[k]) + chart[1] * T(b2[k]);
    const T x1[3] = {T(u1[0]) / f1[0], T(u1[1]) / f1[0], T(1)};
    const T x2[3] = {T(u2[0]) / f2[0], T(u2[1]) / f2[0], T(1)};
    T r1[3];
    ceres::AngleAxisRotatePoint(rotation, x1, r1);
    // Epipolar line of x1 in image 2: E x1 = t x (R x1); of x2 in image 1:
    // E^T x2 = -R^T (t x x2). Both in normalised units.
    T l2[3], tx2[3], l1[3];
    ceres::CrossProduct(t, r1, l2);
    ceres::CrossProduct(t, x2, tx2);
    const T inverse[3] = {-rotation[0], -rotation[1], -rotation[2]};
    ceres::AngleAxisRotatePoint(inverse, tx2, l1);
    const T e = ceres::DotProduct(x2, l2);
    // Pixel lines: F u1 = K2^-T l2, F^T u2 = K1^-T l1: their first two
    // entries are the normalised ones divided by the focal lengths.
    const T a = l2[0] / f2[0], b = l2[1] / f2[0], c = l1[0] / f1[0], d = l1[1] / f1[0];
    residual[0] = e / ceres::sqrt(a * a + b * b + c * c + d * d + T(1e-30));
    return true;
  }
};

// The same with one camera on both sides.
struct SameCameraSampsonCost {
  SampsonCost cost;
  template <typename T>
  bool operator()(const T* f, const T* rotation, const T* chart, T* residual) const {
    return cost(f, f, rotation, chart, residual);
  }
};

struct PairState {
  int index = -1;  // into the input pairs
  std::array<double, 3> rotation{};
  std::array<double, 2> chart{};
  std::vector<SampsonCost> costs;
};

// Orthonormal vectors completing t.
void Complete(const Eigen::Vector3d& t, Eigen::Vector3d* b1, Eigen::Vector3d* b2) {
  const Eigen::Vector3d a = std::abs(t.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  *b1 = t.cross(a).normalized();
  *b2 = t.cross(*b1).normalized();
}

double MedianPairError(const PairState& p, double f1, double f2) {
  std::vector<double> e;
  e.reserve(p.costs.size());
  for (const SampsonCost& c : p.costs) {
    double r = 0;
    c(&f1, &f2, p.rotation.data(), p.chart.data(), &r);
    e.push_back(std::abs(r));
  }
  return Median(e);
}

// Every pair with a free camera: its correspondences as offsets from the
// principal points at the start focal lengths `focal`, and a start pose by
// the 5-point method (a pair without one is marked in `pair_ok`).
std::vector<PairState> StartPairs(const std::vector<CalibrationPair>& pairs, const std::map<int64_t, Camera>& cameras,
                                  const std::set<int64_t>& free, const std::map<int64_t, double>& focal,
                                  const ViewGraphCalibrationOptions& o, std::vector<bool>* pair_ok) {
  std::vector<PairState> states;
  for (size_t k = 0; k < pairs.size(); ++k) {
    const CalibrationPair& p = pairs[k];
    if (!free.count(p.camera_id1) && !free.count(p.camera_id2)) continue;
    const Camera& c1 = cameras.at(p.camera_id1);
    const Camera& c2 = cameras.at(p.camera_id2);
    const size_t n = p.points1.size();
    if (n < 8) continue;
    const size_t step = std::max<size_t>(1, (n + o.max_correspondences_per_pair - 1) / o.max_correspondences_per_pair);
    std::vector<Eigen::Vector2d> x1, x2;
    for (size_t q = 0; q < n; q += step) {
      x1.push_back(c1.ImageToWorld(p.points1[q]));
      x2.push_back(c2.ImageToWorld(p.points2[q]));
    }
    const double threshold = o.max_pair_error_px / (0.5 * (focal.at(p.camera_id1) + focal.at(p.camera_id2)));
    const RelativePoseResult pose = EstimateRelativePose(x1, x2, threshold, 0.9999, 2000, true);
    if (!pose.success || pose.t.squaredNorm() < 0.5) {
      (*pair_ok)[k] = false;
      continue;
    }
    PairState s;
    s.index = static_cast<int>(k);
    const Eigen::AngleAxisd aa(pose.R);
    const Eigen::Vector3d v = aa.angle() * aa.axis();
    s.rotation = {v.x(), v.y(), v.z()};
    Eigen::Vector3d b1, b2;
    Complete(pose.t, &b1, &b2);
    for (size_t q = 0; q < x1.size(); ++q) {
      s.costs.push_back({x1[q] * focal.at(p.camera_id1), x2[q] * focal.at(p.camera_id2), pose.t, b1, b2});
    }
    states.push_back(std::move(s));
  }
  return states;
}

}  // namespace

ViewGraphCalibrationReport CalibrateViewGraph(const std::vector<CalibrationPair>& pairs,
                                              std::map<int64_t, Camera>* cameras,
                                              const ViewGraphCalibrationOptions& o,
                                              const std::map<int64_t, double>& database) {
  o.Check();
  Timer timer;
  ViewGraphCalibrationReport rep;
  rep.pair_ok.assign(pairs.size(), true);
  std::map<int64_t, double> focal;  // the parameter blocks
  for (const CalibrationPair& p : pairs) {
    for (int64_t id : {p.camera_id1, p.camera_id2}) focal.emplace(id, cameras->at(id).MeanFocalLength());
  }
  std::set<int64_t> free;
  for (const auto& [id, f] : focal) {
    if (!cameras->at(id).prior_focal_length) free.insert(id);
  }
  if (free.empty()) return rep;

  std::vector<PairState> states = StartPairs(pairs, *cameras, free, focal, o, &rep.pair_ok);
  rep.pairs_used = static_cast<int>(states.size());
  if (states.empty()) return rep;

  const std::map<int64_t, double> start = focal;
  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  ceres::CauchyLoss loss(o.loss_scale_px);
  for (PairState& s : states) {
    const CalibrationPair& p = pairs[s.index];
    for (const SampsonCost& c : s.costs) {
      if (p.camera_id1 == p.camera_id2) {
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<SameCameraSampsonCost, 1, 1, 3, 2>(
                                     new SameCameraSampsonCost{c}),
                                 &loss, &focal[p.camera_id1], s.rotation.data(), s.chart.data());
      } else {
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<SampsonCost, 1, 1, 1, 3, 2>(new SampsonCost(c)),
                                 &loss, &focal[p.camera_id1], &focal[p.camera_id2], s.rotation.data(),
                                 s.chart.data());
      }
    }
  }
  for (auto& [id, f] : focal) {
    if (!free.count(id)) {
      problem.SetParameterBlockConstant(&f);
      continue;
    }
    const Camera& c = cameras->at(id);
    const double size = static_cast<double>(std::max(c.width, c.height));
    problem.SetParameterLowerBound(&f, 0, 0.5 * o.min_focal_ratio * size);
    problem.SetParameterUpperBound(&f, 0, 2.0 * o.max_focal_ratio * size);
  }
  ceres::Solver::Options solver;
  solver.linear_solver_type = free.size() <= 1000 ? ceres::DENSE_SCHUR : ceres::SPARSE_SCHUR;
  solver.max_num_iterations = o.max_num_iterations;
  solver.num_threads = SolverThreads(problem);
  solver.logging_type = ceres::SILENT;

  // Solve; drop the pairs that disagree with the result; solve again once.
  for (int round = 0; round < 2; ++round) {
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &problem, &summary);
    rep.iterations += static_cast<int>(summary.iterations.size());
    int rejected = 0;
    std::vector<double> kept_errors;
    for (PairState& s : states) {
      if (!rep.pair_ok[s.index]) continue;
      const CalibrationPair& p = pairs[s.index];
      const double e = MedianPairError(s, focal[p.camera_id1], focal[p.camera_id2]);
      if (e > o.max_pair_error_px) {
        rep.pair_ok[s.index] = false;
        problem.RemoveParameterBlock(s.chart.data());
        problem.RemoveParameterBlock(s.rotation.data());
        ++rejected;
      } else {
        kept_errors.push_back(e);
      }
    }
    rep.pairs_rejected += rejected;
    rep.median_pair_error_px = kept_errors.empty() ? 0.0 : Median(kept_errors);
    if (rejected == 0 || kept_errors.empty()) break;
  }

  for (int64_t id : free) {
    Camera& c = cameras->at(id);
    const double size = static_cast<double>(std::max(c.width, c.height));
    const double f = focal.at(id);
    const auto near = [&](double reference) {
      const double change = f / reference;
      return change <= o.max_focal_change && change >= 1 / o.max_focal_change;
    };
    const auto from_database = database.find(id);
    const bool changed_little = near(start.at(id)) || (from_database != database.end() && near(from_database->second));
    if (f < o.min_focal_ratio * size || f > o.max_focal_ratio * size || !changed_little) {
      rep.cameras_not_accepted.push_back(id);
      continue;
    }
    rep.focal[id] = {start.at(id), f};
    c.SetFocalLength(f);
  }
  rep.seconds = timer.ElapsedSeconds();
  return rep;
}

void ViewGraphCalibrationOptions::Check() const {
  CheckOption(max_pair_error_px > 0, "PoseGraph.calibration_max_pair_error_px", max_pair_error_px, "must be positive");
  RGM_CHECK(max_correspondences_per_pair >= 8 && loss_scale_px > 0 && max_num_iterations > 0)
      << "view graph calibration: max_correspondences_per_pair >= 8, loss_scale_px > 0, max_num_iterations > 0";
  RGM_CHECK(min_focal_ratio > 0 && max_focal_ratio > min_focal_ratio && max_focal_change > 1)
      << "view graph calibration: focal ratio bounds";
}

}  // namespace rgm
