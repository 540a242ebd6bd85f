// Rotation and position averaging on synthetic view graphs with noise and
// outlier edges, the triangle filter, self-calibration and the g2o format.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <fstream>
#include <random>
#include <set>

#include "posegraph/g2o_io.h"
#include "posegraph/global_mapper.h"
#include "sfm/metrics.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

Eigen::Matrix3d RandomRotation(std::mt19937& rng, double max_angle_rad) {
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u(0, max_angle_rad);
  const Eigen::Vector3d axis = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
  return Eigen::AngleAxisd(u(rng), axis).toRotationMatrix();
}

// A small rotation of normally distributed angle (sigma in degrees).
Eigen::Matrix3d Noise(std::mt19937& rng, double sigma_deg) {
  std::normal_distribution<double> n(0, 1);
  const Eigen::Vector3d axis = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
  return Eigen::AngleAxisd(sigma_deg * M_PI / 180 * n(rng), axis).toRotationMatrix();
}

struct SyntheticGraph {
  ViewGraph graph;
  std::map<int64_t, Eigen::Matrix3d> R;  // true cam_from_world
  std::map<int64_t, Eigen::Vector3d> C;  // true centres
  std::set<std::pair<int64_t, int64_t>> outliers;
};

// Cameras scattered in a box looking roughly at the origin; each pair is an
// edge with probability `density`; a share `outlier_ratio` of the edges gets
// a random relative pose.
SyntheticGraph MakeGraph(int n, double density, double noise_deg, double outlier_ratio, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1), p(0, 1);
  SyntheticGraph s;
  for (int i = 1; i <= n; ++i) {
    s.graph.images[i] = Image{i, "im" + std::to_string(i), 1};
    s.C[i] = Eigen::Vector3d(4 * u(rng), 4 * u(rng), 4 * u(rng));
    s.R[i] = RandomRotation(rng, M_PI);
  }
  for (int i = 1; i <= n; ++i) {
    for (int j = i + 1; j <= n; ++j) {
      if (p(rng) > density) continue;
      ViewGraphEdge e;
      e.image_id1 = i;
      e.image_id2 = j;
      e.num_inliers = 100 + static_cast<int>(400 * p(rng));
      if (p(rng) < outlier_ratio) {
        e.R = RandomRotation(rng, M_PI);
        e.t = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
        s.outliers.insert({i, j});
      } else {
        e.R = Noise(rng, noise_deg) * s.R[j] * s.R[i].transpose();
        const Eigen::Vector3d t = s.R[j] * (s.C[i] - s.C[j]);
        e.t = (Noise(rng, noise_deg) * t).normalized();
      }
      s.graph.edges.push_back(e);
    }
  }
  return s;
}

std::vector<double> RotationErrors(const std::map<int64_t, Eigen::Matrix3d>& est,
                                   const std::map<int64_t, Eigen::Matrix3d>& gt) {
  // Gauge: the best global rotation A with R_est A ~ R_gt.
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (const auto& [id, R] : est) sum += R.transpose() * gt.at(id);
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d A = svd.matrixU() * svd.matrixV().transpose();
  std::vector<double> errors;
  for (const auto& [id, R] : est) errors.push_back(RotationAngleDeg(R * A * gt.at(id).transpose()));
  return errors;
}

TEST(RotationAveraging, NoisyGraphWithTwentyPercentOutliersUnderOneDegree) {
  SyntheticGraph s = MakeGraph(40, 0.35, 1.0, 0.2, 3);
  ASSERT_GT(s.outliers.size(), 20u);
  const auto R = AverageRotations(s.graph, RotationAveragingOptions());
  ASSERT_EQ(R.size(), 40u);
  const auto errors = RotationErrors(R, s.R);
  std::printf("rotation error: median %.3f deg, max %.3f deg\n", Median(errors),
              *std::max_element(errors.begin(), errors.end()));
  EXPECT_LT(Median(errors), 1.0);
  // The chordal start alone is visibly worse: the robust refinement matters.
  RotationAveragingOptions chordal;
  chordal.refine = false;
  chordal.irls_iterations = 0;
  const auto plain = RotationErrors(AverageRotations(s.graph, chordal), s.R);
  EXPECT_GT(Median(plain), Median(errors));
}

TEST(RotationAveraging, ExactGraphIsRecoveredExactly) {
  SyntheticGraph s = MakeGraph(12, 0.6, 0.0, 0.0, 5);
  const auto errors = RotationErrors(AverageRotations(s.graph, RotationAveragingOptions()), s.R);
  for (double e : errors) EXPECT_LT(e, 1e-4);
}

TEST(ViewGraph, TriangleFilterDropsMostOutliersAndFewInliers) {
  SyntheticGraph s = MakeGraph(40, 0.35, 1.0, 0.2, 7);
  const size_t before = s.graph.edges.size();
  const int dropped = FilterByTriangles(&s.graph, 5.0);
  int outliers_left = 0;
  for (const auto& e : s.graph.edges) outliers_left += s.outliers.count({e.image_id1, e.image_id2}) ? 1 : 0;
  const int outliers_dropped = static_cast<int>(s.outliers.size()) - outliers_left;
  const int inliers_dropped = dropped - outliers_dropped;
  std::printf("dropped %d of %zu edges: %d of %zu outliers, %d inliers\n", dropped, before, outliers_dropped,
              s.outliers.size(), inliers_dropped);
  EXPECT_GE(outliers_dropped, static_cast<int>(0.9 * s.outliers.size()));
  EXPECT_LE(inliers_dropped, static_cast<int>(0.08 * (before - s.outliers.size())));
}

TEST(PositionAveraging, CentresCorrectUpToSimilarity) {
  SyntheticGraph s = MakeGraph(30, 0.4, 0.5, 0.2, 11);
  FilterByTriangles(&s.graph, 5.0);
  const auto R = AverageRotations(s.graph, RotationAveragingOptions());
  TranslationAveragingReport report;
  const auto C = AveragePositions(s.graph, R, TranslationAveragingOptions(), &report);
  // Cameras held by a single edge are left out, not guessed.
  ASSERT_GE(C.size(), 27u);
  EXPECT_EQ(C.size() + report.images_unconstrained, 30u);
  std::vector<Eigen::Vector3d> est, gt;
  for (const auto& [id, c] : C) est.push_back(c), gt.push_back(s.C.at(id));
  const Similarity sim = AlignPoints(est, gt);
  std::vector<double> errors;
  for (size_t k = 0; k < est.size(); ++k) errors.push_back((sim.Apply(est[k]) - gt[k]).norm());
  // The cameras span a box of side 8.
  std::printf("centre error: median %.4f, max %.4f (box side 8); %d edges rejected\n", Median(errors),
              *std::max_element(errors.begin(), errors.end()), report.edges_rejected);
  EXPECT_LT(Median(errors), 0.08);
  EXPECT_LT(*std::max_element(errors.begin(), errors.end()), 0.4);
}

TEST(PositionAveraging, ExactDirectionsGiveExactCentres) {
  SyntheticGraph s = MakeGraph(10, 0.7, 0.0, 0.0, 13);
  const auto C = AveragePositions(s.graph, s.R, TranslationAveragingOptions());
  std::vector<Eigen::Vector3d> est, gt;
  for (const auto& [id, c] : C) est.push_back(c), gt.push_back(s.C.at(id));
  const Similarity sim = AlignPoints(est, gt);
  for (size_t k = 0; k < est.size(); ++k) EXPECT_LT((sim.Apply(est[k]) - gt[k]).norm(), 1e-4);
}

TEST(ViewGraph, SelfCalibrationRecoversTheFocalLength) {
  std::mt19937 rng(17);
  const double f = 812, cx = 320, cy = 240;
  Eigen::Matrix3d K;
  K << f, 0, cx, 0, f, cy, 0, 0, 1;
  std::vector<Eigen::Matrix3d> Fs;
  std::vector<double> w;
  for (int k = 0; k < 10; ++k) {
    const Eigen::Matrix3d R = RandomRotation(rng, 0.5);
    std::uniform_real_distribution<double> u(-1, 1);
    const Eigen::Vector3d t = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    Eigen::Matrix3d tx;
    tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
    Fs.push_back(K.inverse().transpose() * tx * R * K.inverse());
    w.push_back(1);
  }
  // Two wrong F's must not move it.
  Fs.push_back(Eigen::Matrix3d::Random());
  Fs.push_back(Eigen::Matrix3d::Random());
  w.push_back(1), w.push_back(1);
  const double est = SelfCalibrateFocal(Fs, w, cx, cy, 200, 3000);
  EXPECT_NEAR(est, f, 0.01 * f);
  EXPECT_EQ(SelfCalibrateFocal({Fs[0], Fs[1]}, {1, 1}, cx, cy, 200, 3000), 0.0);
}

TEST(ViewGraph, LargestComponentIsKept) {
  SyntheticGraph s = MakeGraph(8, 1.0, 0.0, 0.0, 19);
  // Image 9 and 10 form their own component.
  s.graph.images[9] = Image{9, "im9", 1};
  s.graph.images[10] = Image{10, "im10", 1};
  ViewGraphEdge e;
  e.image_id1 = 9, e.image_id2 = 10, e.num_inliers = 50;
  e.t = Eigen::Vector3d::UnitX();
  s.graph.edges.push_back(e);
  EXPECT_EQ(KeepLargestComponent(&s.graph, false), 2);
  EXPECT_EQ(s.graph.images.size(), 8u);
  for (const auto& edge : s.graph.edges) EXPECT_LE(edge.image_id2, 8);
}

TEST(G2o, WrittenGraphReadsBackTheSame) {
  testing::TempDir dir;
  std::mt19937 rng(23);
  G2oGraph g;
  for (int i = 0; i < 5; ++i) {
    g.vertices[i * 3] = {Eigen::Quaterniond(RandomRotation(rng, M_PI)), Eigen::Vector3d::Random()};
  }
  for (int i = 0; i < 4; ++i) {
    G2oEdge e;
    e.from = i * 3;
    e.to = i * 3 + 3;
    e.measurement = {Eigen::Quaterniond(RandomRotation(rng, 1.0)), Eigen::Vector3d::Random()};
    e.information = Eigen::Matrix<double, 6, 6>::Identity() * (10 + i);
    e.information(0, 4) = e.information(4, 0) = 0.25;
    g.edges.push_back(e);
  }
  WriteG2o(g, dir.File("graph.g2o"));
  const G2oGraph r = ReadG2o(dir.File("graph.g2o"));
  ASSERT_EQ(r.vertices.size(), g.vertices.size());
  for (const auto& [id, T] : g.vertices) {
    ASSERT_TRUE(r.vertices.count(id));
    EXPECT_LT((r.vertices.at(id).p - T.p).norm(), 1e-12);
    EXPECT_LT(r.vertices.at(id).q.angularDistance(T.q), 1e-9);
  }
  ASSERT_EQ(r.edges.size(), g.edges.size());
  for (size_t k = 0; k < g.edges.size(); ++k) {
    EXPECT_EQ(r.edges[k].from, g.edges[k].from);
    EXPECT_EQ(r.edges[k].to, g.edges[k].to);
    EXPECT_LT((r.edges[k].measurement.p - g.edges[k].measurement.p).norm(), 1e-12);
    EXPECT_LT(r.edges[k].measurement.q.angularDistance(g.edges[k].measurement.q), 1e-9);
    EXPECT_LT((r.edges[k].information - g.edges[k].information).norm(), 1e-12);
  }
}

TEST(G2o, MalformedFileNamesTheLine) {
  testing::TempDir dir;
  {
    std::ofstream out(dir.File("bad.g2o"));
    out << "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1 1 0\n";
  }
  try {
    ReadG2o(dir.File("bad.g2o"));
    FAIL() << "expected a UserError";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.g2o:2"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace rgm
