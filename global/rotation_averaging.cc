#include "global/rotation_averaging.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <algorithm>

#include "global/solve.h"
#include "sfm/metrics.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& M) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

// Residual of edge i->j: angle-axis of R_ij^T R_j R_i^T.
struct RotationResidual {
  explicit RotationResidual(const Eigen::Matrix3d& R_ij) : R_ij(R_ij) {}
  template <typename T>
  bool operator()(const T* aa_i, const T* aa_j, T* residual) const {
    T Ri[9], Rj[9];  // column-major
    ceres::AngleAxisToRotationMatrix(aa_i, Ri);
    ceres::AngleAxisToRotationMatrix(aa_j, Rj);
    // M = R_j R_i^T, then E = R_ij^T M.
    T M[9], E[9];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        T s(0);
        for (int k = 0; k < 3; ++k) s += Rj[k * 3 + r] * Ri[k * 3 + c];
        M[c * 3 + r] = s;
      }
    }
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        T s(0);
        for (int k = 0; k < 3; ++k) s += T(R_ij(k, r)) * M[c * 3 + k];
        E[c * 3 + r] = s;
      }
    }
    ceres::RotationMatrixToAngleAxis(E, residual);
    return true;
  }
  Eigen::Matrix3d R_ij;
};

}  // namespace

double EdgeRotationErrorDeg(const ViewGraphEdge& e, const std::map<int64_t, Eigen::Matrix3d>& R) {
  return RotationAngleDeg(e.R.transpose() * R.at(e.image_id2) * R.at(e.image_id1).transpose());
}

namespace {

// The image with most edges: the gauge, held at the identity.
int64_t RootImage(const ViewGraph& graph) {
  std::map<int64_t, int> degree;
  for (const auto& e : graph.edges) degree[e.image_id1]++, degree[e.image_id2]++;
  int64_t root = graph.images.begin()->first;
  for (const auto& [id, d] : degree) {
    if (d > degree[root]) root = id;
  }
  return root;
}

// The rotations along the maximum spanning tree of the inlier counts
// (Kruskal), from the root (GLOMAP's start): each image reached through its
// strongest chain of pairs, so a minority of wrong edges, however
// consistent among themselves, cannot pull it.
std::map<int64_t, Eigen::Matrix3d> SpanningTreeRotations(const ViewGraph& graph, int64_t root) {
  std::vector<size_t> order(graph.edges.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return graph.edges[a].num_inliers > graph.edges[b].num_inliers; });
  std::map<int64_t, int64_t> parent;
  for (const auto& [id, im] : graph.images) parent[id] = id;
  auto find = [&](int64_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::map<int64_t, std::vector<size_t>> tree;  // image -> its tree edges
  for (size_t k : order) {
    const auto& e = graph.edges[k];
    const int64_t a = find(e.image_id1), b = find(e.image_id2);
    if (a == b) continue;
    parent[a] = b;
    tree[e.image_id1].push_back(k);
    tree[e.image_id2].push_back(k);
  }
  std::map<int64_t, Eigen::Matrix3d> rotations = {{root, Eigen::Matrix3d::Identity()}};
  std::vector<int64_t> queue = {root};
  for (size_t q = 0; q < queue.size(); ++q) {
    const int64_t at = queue[q];
    for (size_t k : tree[at]) {
      const auto& e = graph.edges[k];
      const int64_t other = e.image_id1 == at ? e.image_id2 : e.image_id1;
      if (rotations.count(other)) continue;
      // cam2_from_world = R_12 cam1_from_world.
      rotations[other] = e.image_id1 == at ? Eigen::Matrix3d(e.R * rotations[at]) : Eigen::Matrix3d(e.R.transpose() * rotations[at]);
      queue.push_back(other);
    }
  }
  for (const auto& [id, im] : graph.images) rotations.emplace(id, Eigen::Matrix3d::Identity());  // unreachable: none in a connected graph
  return rotations;
}

// The weighted chordal solution, reweighted by a Cauchy function of the
// residual angle.
std::map<int64_t, Eigen::Matrix3d> ChordalRotations(const ViewGraph& graph, int64_t root, const RotationAveragingOptions& o,
                                                    std::vector<double>* base_weights) {
  std::map<int64_t, Eigen::Matrix3d> rotations;
  std::map<int64_t, int> index;
  std::vector<int64_t> ids;
  for (const auto& [id, im] : graph.images) {
    if (id == root) continue;
    index[id] = static_cast<int>(ids.size());
    ids.push_back(id);
  }
  const int n = static_cast<int>(ids.size());
  for (const auto& [id, im] : graph.images) rotations[id] = Eigen::Matrix3d::Identity();
  if (n == 0) return rotations;

  // Chordal: min sum w ||R_j - R_ij R_i||_F^2; the three columns of every
  // R_i share one linear system. Weights start from the inlier counts and
  // are reweighted by a Cauchy function of the residual angle.
  std::vector<double> base(graph.edges.size()), weight(graph.edges.size());
  for (size_t k = 0; k < graph.edges.size(); ++k) {
    base[k] = std::sqrt(static_cast<double>(std::max(1, graph.edges[k].num_inliers)));
    weight[k] = base[k];
  }
  const double chordal_scale = 2 * std::sin(0.5 * 5.0 * M_PI / 180.0) * std::sqrt(2.0);  // ~5 degrees
  for (int round = 0; round <= o.irls_iterations; ++round) {
    std::vector<Eigen::Triplet<double>> triplets;
    Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(3 * n, 3);
    auto add_block = [&](int a, int b, const Eigen::Matrix3d& B) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) triplets.emplace_back(3 * a + r, 3 * b + c, B(r, c));
    };
    for (size_t k = 0; k < graph.edges.size(); ++k) {
      const auto& e = graph.edges[k];
      const double w = weight[k];
      // Residual R_j x - R_ij R_i x per column x: blocks A_j = I, A_i = -R_ij.
      const Eigen::Matrix3d Ai = -e.R, Aj = Eigen::Matrix3d::Identity();
      const bool fi = e.image_id1 == root, fj = e.image_id2 == root;
      const int i = fi ? -1 : index.at(e.image_id1), j = fj ? -1 : index.at(e.image_id2);
      if (!fi) add_block(i, i, w * Ai.transpose() * Ai);
      if (!fj) add_block(j, j, w * Aj.transpose() * Aj);
      if (!fi && !fj) {
        add_block(i, j, w * Ai.transpose() * Aj);
        add_block(j, i, w * Aj.transpose() * Ai);
      }
      // The root's rotation (identity) moves to the right-hand side.
      if (fi && !fj) rhs.block<3, 3>(3 * j, 0) -= w * Aj.transpose() * Ai;
      if (fj && !fi) rhs.block<3, 3>(3 * i, 0) -= w * Ai.transpose() * Aj;
    }
    Eigen::SparseMatrix<double> A(3 * n, 3 * n);
    A.setFromTriplets(triplets.begin(), triplets.end());
    for (int d = 0; d < 3 * n; ++d) A.coeffRef(d, d) += 1e-9;
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
    RGM_CHECK(solver.info() == Eigen::Success) << "rotation averaging: the view graph is not connected";
    const Eigen::MatrixXd X = solver.solve(rhs);
    for (int a = 0; a < n; ++a) rotations[ids[a]] = NearestRotation(X.block<3, 3>(3 * a, 0));
    for (size_t k = 0; k < graph.edges.size(); ++k) {
      const auto& e = graph.edges[k];
      const double r = (rotations[e.image_id2] - e.R * rotations[e.image_id1]).norm() / chordal_scale;
      weight[k] = base[k] / (1 + r * r);
    }
  }
  *base_weights = base;
  return rotations;
}

// Robust refinement (Cauchy) of the angle-axis residuals from `rotations`.
void RefineRotations(const ViewGraph& graph, int64_t root, const std::vector<double>& base,
                     const RotationAveragingOptions& o, std::map<int64_t, Eigen::Matrix3d>* rotations_io) {
  std::map<int64_t, Eigen::Matrix3d>& rotations = *rotations_io;
  std::map<int64_t, Eigen::Vector3d> aa;
  for (const auto& [id, R] : rotations) {
    const Eigen::Matrix3d Rc = R;  // ceres expects column-major
    ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(Rc.data()), aa[id].data());
  }
  ceres::Problem problem;
  const double scale = o.loss_scale_deg * M_PI / 180.0;
  double mean_base = 0;
  for (double b : base) mean_base += b / base.size();
  for (size_t k = 0; k < graph.edges.size(); ++k) {
    const auto& e = graph.edges[k];
    auto* cost = new ceres::AutoDiffCostFunction<RotationResidual, 3, 3, 3>(new RotationResidual(e.R));
    auto* loss = new ceres::ScaledLoss(new ceres::CauchyLoss(scale), base[k] / mean_base, ceres::TAKE_OWNERSHIP);
    problem.AddResidualBlock(cost, loss, aa[e.image_id1].data(), aa[e.image_id2].data());
  }
  if (problem.HasParameterBlock(aa[root].data())) problem.SetParameterBlockConstant(aa[root].data());
  SolveAveraging(&problem, o.max_num_iterations, 1e-10);
  for (auto& [id, R] : rotations) {
    double m[9];
    ceres::AngleAxisToRotationMatrix(aa[id].data(), ceres::ColumnMajorAdapter3x3(m));
    R = Eigen::Map<const Eigen::Matrix3d>(m);
  }
}

// Inliers of the edges the rotations agree with to within 5 degrees: how
// much of the graph a solution explains.
double Support(const ViewGraph& graph, const std::map<int64_t, Eigen::Matrix3d>& rotations) {
  double support = 0;
  for (const auto& e : graph.edges) support += EdgeRotationErrorDeg(e, rotations) < 5.0 ? e.num_inliers : 0;
  return support;
}

}  // namespace

std::map<int64_t, Eigen::Matrix3d> AverageRotations(const ViewGraph& graph, const RotationAveragingOptions& o) {
  o.Check();
  if (graph.images.empty()) return {};
  const int64_t root = RootImage(graph);
  std::vector<double> base;
  std::map<int64_t, Eigen::Matrix3d> chordal = ChordalRotations(graph, root, o, &base);
  if (!o.refine || graph.edges.empty()) return chordal;
  RefineRotations(graph, root, base, o, &chordal);
  if (!o.spanning_tree_start) return chordal;
  // Where wrong pairs are many and agree among themselves (a repeated
  // facade: each view also matches the opposite wall, and those matches
  // compose consistently), the chordal start follows them and so does any
  // count of agreeing edges: on the rendered courtyard the wrong solution
  // explains 1.24x the inliers of the right one. The strongest pairs are
  // the neighbours', so the spanning tree's start is kept (as GLOMAP does)
  // unless the chordal one explains over `chordal_support_ratio` times as
  // much, as when a wrong pair with many inliers broke the tree.
  std::map<int64_t, Eigen::Matrix3d> tree = SpanningTreeRotations(graph, root);
  RefineRotations(graph, root, base, o, &tree);
  const double s_chordal = Support(graph, chordal), s_tree = Support(graph, tree);
  const bool keep_tree = s_chordal <= o.chordal_support_ratio * s_tree;
  LOG_INFO << "rotation averaging: from the spanning tree of the strongest pairs " << s_tree
           << " inliers within 5 deg, from the chordal start " << s_chordal << "; kept the "
           << (keep_tree ? "spanning tree's" : "chordal start's");
  return keep_tree ? tree : chordal;
}

void RotationAveragingOptions::Check() const {
  CheckOption(loss_scale_deg > 0, "PoseGraph.rotation_loss_scale_deg", loss_scale_deg, "must be positive");
  RGM_CHECK(irls_iterations >= 0 && max_num_iterations > 0) << "rotation averaging: iteration counts";
}

}  // namespace rgm
