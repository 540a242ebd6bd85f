#include "global/translation_averaging.h"

#include <ceres/ceres.h>

#include <Eigen/Sparse>
#include <algorithm>
#include <random>

#include "global/solve.h"
#include "sfm/metrics.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

// LUD's residual c_j - c_i - d_ij v_ij with d_ij = 1 + s_ij^2: the bound
// d_ij >= 1 without box constraints (which stall Ceres' projected steps).
struct DirectionResidual {
  explicit DirectionResidual(const Eigen::Vector3d& v) : v(v) {}
  template <typename T>
  bool operator()(const T* ci, const T* cj, const T* s, T* r) const {
    const T d = T(1) + s[0] * s[0];
    for (int k = 0; k < 3; ++k) r[k] = cj[k] - ci[k] - d * T(v[k]);
    return true;
  }
  Eigen::Vector3d v;
};

Eigen::Matrix3d Cross(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// Linear start: min sum w ||v_ij x (c_j - c_i)||^2 with c_root = 0 and one
// edge's length fixed to 1, reweighted (Cauchy on the angle) against
// outliers. Then scaled so that nearly every edge is at least 1 long.
void LinearInit(const std::vector<const ViewGraphEdge*>& edges, const std::vector<Eigen::Vector3d>& v, int64_t root,
                std::map<int64_t, Eigen::Vector3d>* centres) {
  std::map<int64_t, int> index;
  for (const auto& [id, c] : *centres) {
    if (id != root) index.emplace(id, static_cast<int>(index.size()));
  }
  const int n = static_cast<int>(index.size());
  size_t anchor = 0;
  for (size_t k = 0; k < edges.size(); ++k) {
    if (edges[k]->num_inliers > edges[anchor]->num_inliers) anchor = k;
  }
  std::vector<double> w(edges.size(), 1.0);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(3 * n);
  for (int round = 0; round < 4; ++round) {
    std::vector<Eigen::Triplet<double>> t;
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(3 * n);
    auto block = [&](int a, int b, const Eigen::Matrix3d& B) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) t.emplace_back(3 * a + r, 3 * b + c, B(r, c));
    };
    for (size_t k = 0; k < edges.size(); ++k) {
      // Residual X (c_j - c_i): blocks -X for i, X for j.
      const Eigen::Matrix3d X = Cross(v[k]);
      const Eigen::Matrix3d XtX = w[k] * X.transpose() * X;
      const int64_t i = edges[k]->image_id1, j = edges[k]->image_id2;
      const bool fi = i == root, fj = j == root;
      if (!fi) block(index[i], index[i], XtX);
      if (!fj) block(index[j], index[j], XtX);
      if (!fi && !fj) block(index[i], index[j], -XtX), block(index[j], index[i], -XtX);
    }
    {
      // Anchor: v . (c_j - c_i) = 1, heavily weighted.
      const double wa = 100.0 * edges.size();
      const Eigen::Vector3d& a = v[anchor];
      const int64_t i = edges[anchor]->image_id1, j = edges[anchor]->image_id2;
      const Eigen::Matrix3d aa = wa * a * a.transpose();
      if (i != root) block(index[i], index[i], aa), rhs.segment<3>(3 * index[i]) -= wa * a;
      if (j != root) block(index[j], index[j], aa), rhs.segment<3>(3 * index[j]) += wa * a;
      if (i != root && j != root) block(index[i], index[j], -aa), block(index[j], index[i], -aa);
    }
    Eigen::SparseMatrix<double> A(3 * n, 3 * n);
    A.setFromTriplets(t.begin(), t.end());
    for (int d = 0; d < 3 * n; ++d) A.coeffRef(d, d) += 1e-9;
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
    if (solver.info() != Eigen::Success) return;  // keep the random start
    x = solver.solve(rhs);
    auto c = [&](int64_t id) { return id == root ? Eigen::Vector3d::Zero() : Eigen::Vector3d(x.segment<3>(3 * index[id])); };
    const double scale = std::sin(5.0 * M_PI / 180.0);
    for (size_t k = 0; k < edges.size(); ++k) {
      const Eigen::Vector3d d = c(edges[k]->image_id2) - c(edges[k]->image_id1);
      const double r = d.norm() > 0 ? d.cross(v[k]).norm() / d.norm() / scale : 1e3;
      w[k] = 1 / (1 + r * r);
    }
  }
  // Scale so that every edge the reweighting trusts projects to at least 1.
  double shortest = 1e300;
  for (size_t k = 0; k < edges.size(); ++k) {
    if (w[k] < 0.5) continue;
    const int64_t i = edges[k]->image_id1, j = edges[k]->image_id2;
    const Eigen::Vector3d ci = i == root ? Eigen::Vector3d::Zero() : Eigen::Vector3d(x.segment<3>(3 * index[i]));
    const Eigen::Vector3d cj = j == root ? Eigen::Vector3d::Zero() : Eigen::Vector3d(x.segment<3>(3 * index[j]));
    shortest = std::min(shortest, std::abs((cj - ci).dot(v[k])));
  }
  if (!(shortest > 1e-9 && shortest < 1e300)) return;
  for (auto& [id, c] : *centres) {
    c = id == root ? Eigen::Vector3d::Zero() : Eigen::Vector3d(x.segment<3>(3 * index[id]) / shortest);
  }
}

// One LUD solve over the given edges, from the centres given.
void Solve(const std::vector<const ViewGraphEdge*>& edges, const std::vector<Eigen::Vector3d>& directions,
           int64_t root, const TranslationAveragingOptions& o, std::map<int64_t, Eigen::Vector3d>* centres) {
  ceres::Problem problem;
  std::vector<double> s(edges.size());
  for (size_t k = 0; k < edges.size(); ++k) {
    // Start d_ij at the current projected length (at least 1).
    const Eigen::Vector3d d = (*centres)[edges[k]->image_id2] - (*centres)[edges[k]->image_id1];
    s[k] = std::sqrt(std::max(d.dot(directions[k]) - 1.0, 0.01));
    auto* cost = new ceres::AutoDiffCostFunction<DirectionResidual, 3, 3, 3, 1>(new DirectionResidual(directions[k]));
    // Pseudo-Huber on the residual's norm: SoftL1 of its square.
    problem.AddResidualBlock(cost, new ceres::SoftLOneLoss(o.loss_scale), (*centres)[edges[k]->image_id1].data(),
                             (*centres)[edges[k]->image_id2].data(), &s[k]);
  }
  problem.SetParameterBlockConstant((*centres)[root].data());
  SolveAveraging(&problem, o.max_num_iterations, 1e-12);
}

}  // namespace

Eigen::Vector3d EdgeDirection(const ViewGraphEdge& e, const std::map<int64_t, Eigen::Matrix3d>& R) {
  // t_ij = R_j (c_i - c_j), so c_j - c_i is along -R_j^T t_ij.
  return (-R.at(e.image_id2).transpose() * e.t).normalized();
}

std::map<int64_t, Eigen::Vector3d> AverageTranslations(const ViewGraph& graph,
                                                    const std::map<int64_t, Eigen::Matrix3d>& rotations,
                                                    const TranslationAveragingOptions& o,
                                                    TranslationAveragingReport* report) {
  o.Check();
  // A camera with one translation edge can slide along it: cameras with
  // fewer than two are removed, repeatedly, before solving.
  std::vector<const ViewGraphEdge*> candidates;
  for (const auto& e : graph.edges) {
    if (e.HasTranslation()) candidates.push_back(&e);
  }
  std::map<int64_t, int> degree;
  for (bool changed = true; changed;) {
    degree.clear();
    for (const auto* e : candidates) degree[e->image_id1]++, degree[e->image_id2]++;
    std::vector<const ViewGraphEdge*> kept;
    for (const auto* e : candidates) {
      if (degree[e->image_id1] >= 2 && degree[e->image_id2] >= 2) kept.push_back(e);
    }
    changed = kept.size() < candidates.size();
    candidates = std::move(kept);
  }
  degree.clear();
  std::vector<const ViewGraphEdge*> edges;
  std::vector<Eigen::Vector3d> directions;
  for (const auto* e : candidates) {
    edges.push_back(e);
    directions.push_back(EdgeDirection(*e, rotations));
    degree[e->image_id1]++, degree[e->image_id2]++;
  }
  if (report) report->images_unconstrained = static_cast<int>(graph.images.size() - degree.size());
  std::map<int64_t, Eigen::Vector3d> centres;
  if (edges.empty()) return centres;
  int64_t root = degree.begin()->first;
  for (const auto& [id, d] : degree) {
    if (d > degree[root]) root = id;
  }
  // A random start (kept if the linear one fails), then the linear one.
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  for (const auto& [id, d] : degree) centres[id] = id == root ? Eigen::Vector3d::Zero() : Eigen::Vector3d(u(rng), u(rng), u(rng));
  LinearInit(edges, directions, root, &centres);
  Solve(edges, directions, root, o, &centres);

  // Reject edges the solution contradicts, then solve again without them.
  std::vector<const ViewGraphEdge*> kept;
  std::vector<Eigen::Vector3d> kept_directions;
  for (size_t k = 0; k < edges.size(); ++k) {
    const Eigen::Vector3d d = centres[edges[k]->image_id2] - centres[edges[k]->image_id1];
    if (AngleBetweenDeg(d, directions[k]) <= o.max_direction_error_deg) {
      kept.push_back(edges[k]);
      kept_directions.push_back(directions[k]);
    }
  }
  if (report) {
    report->edges_rejected = static_cast<int>(edges.size() - kept.size());
    report->edges_used = static_cast<int>(kept.size());
  }
  if (kept.size() < edges.size()) {
    // Only images still constrained by a kept edge are re-solved.
    std::map<int64_t, Eigen::Vector3d> again;
    for (const auto* e : kept) again[e->image_id1] = centres[e->image_id1], again[e->image_id2] = centres[e->image_id2];
    if (again.count(root)) {
      Solve(kept, kept_directions, root, o, &again);
      for (auto& [id, c] : again) centres[id] = c;
    }
  }
  return centres;
}

void TranslationAveragingOptions::Check() const {
  CheckOption(loss_scale > 0, "PoseGraph.position_loss_scale", loss_scale, "must be positive");
  CheckOption(max_direction_error_deg > 0, "PoseGraph.max_direction_error_deg", max_direction_error_deg,
              "must be positive");
  RGM_CHECK(max_num_iterations > 0) << "translation averaging: max_num_iterations must be positive";
}

}  // namespace rgm
