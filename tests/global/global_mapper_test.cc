// Rotation and position averaging on synthetic view graphs with noise and
// outlier edges, the triangle filter, self-calibration, view-graph
// calibration, joint positioning of cameras and points, and the g2o format.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <fstream>
#include <random>
#include <set>

#include "db/database.h"
#include "global/g2o_io.h"
#include "global/global_mapper.h"
#include "global/view_graph_calibration.h"
#include "synth/courtyard.h"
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
  // One edge at a time, a triangle of two outliers stops counting once one
  // of them is dropped: the other may be left in no counted triangle (52 of
  // the 58 dropped here, and no inlier; all edges over a share at once
  // dropped 56 and 10 inliers). Rotation averaging's own checks follow.
  EXPECT_GE(outliers_dropped, static_cast<int>(0.85 * s.outliers.size()));
  EXPECT_LE(inliers_dropped, static_cast<int>(0.02 * (before - s.outliers.size())));
}

// Image 4's only edges: a strong right one to 3 and a weak wrong one to 1.
// Their one triangle (1, 3, 4) blames both alike; the weaker goes, and with
// it the triangle, so the strong edge stays and image 4 with it.
TEST(ViewGraph, TriangleFilterKeepsTheStrongEdgeBesideAWrongOne) {
  std::mt19937 rng(3);
  std::map<int64_t, Eigen::Matrix3d> R;
  ViewGraph graph;
  for (int i = 1; i <= 4; ++i) {
    graph.images[i] = Image{i, "im" + std::to_string(i), 1};
    R[i] = RandomRotation(rng, M_PI);
  }
  const auto add = [&](int64_t i, int64_t j, int inliers, bool wrong) {
    ViewGraphEdge e;
    e.image_id1 = i;
    e.image_id2 = j;
    e.R = R[j] * R[i].transpose();
    if (wrong) e.R = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY()).toRotationMatrix() * e.R;
    e.num_inliers = inliers;
    graph.edges.push_back(e);
  };
  add(1, 2, 900, false);
  add(1, 3, 800, false);
  add(2, 3, 700, false);
  add(3, 4, 716, false);
  add(1, 4, 76, true);
  EXPECT_EQ(FilterByTriangles(&graph, 5.0), 1);
  std::set<std::pair<int64_t, int64_t>> left;
  for (const auto& e : graph.edges) left.insert({e.image_id1, e.image_id2});
  EXPECT_EQ(left, (std::set<std::pair<int64_t, int64_t>>{{1, 2}, {1, 3}, {2, 3}, {3, 4}}));
}

// The triangle filter judges an edge by its triangles alone: with 2 deg
// noise some right edges sit in triangles that compose past 5 deg and go.
// Checked again against the averaged rotations they come back (the random
// outliers do not), and every image keeps its place.
TEST(GlobalMapper, TriangleFilterDropsThatAgreeWithTheRotationsComeBack) {
  const SyntheticGraph s = MakeGraph(40, 0.35, 2.0, 0.2, 7);
  const auto count = [&](const ViewGraph& g, bool outliers) {
    int n = 0;
    for (const auto& e : g.edges) n += s.outliers.count({e.image_id1, e.image_id2}) == (outliers ? 1u : 0u);
    return n;
  };
  ViewGraph filtered = s.graph;
  FilterByTriangles(&filtered, 5.0);
  const int right = count(s.graph, false), right_after_triangles = count(filtered, false);
  ASSERT_LT(right_after_triangles, right);
  GlobalMapperOptions o;
  o.positioning = Positioning::kTranslationAveraging;
  std::map<bool, int> kept_right, kept_wrong, back;
  for (const bool recheck : {false, true}) {
    ViewGraph g = s.graph;
    GlobalMapperResult r;
    o.recheck_triangle_drops = recheck;
    const GraphPoses poses = PoseViewGraph(&g, o, &r);
    EXPECT_GE(poses.rotations.size(), 39u);
    kept_right[recheck] = count(g, false);
    kept_wrong[recheck] = count(g, true);
    back[recheck] = r.edges_triangle_rechecked;
  }
  std::printf("right edges %d: %d after the triangle filter; after every filter %d without the check, %d with it (%d "
              "back); outliers kept %d / %d\n",
              right, right_after_triangles, kept_right[false], kept_right[true], back[true], kept_wrong[false],
              kept_wrong[true]);
  EXPECT_EQ(back[false], 0);
  EXPECT_GT(back[true], 0);
  EXPECT_GT(kept_right[true], kept_right[false]);
  EXPECT_LE(kept_wrong[true], kept_wrong[false]);
}

TEST(PositionAveraging, CentresCorrectUpToSimilarity) {
  SyntheticGraph s = MakeGraph(30, 0.4, 0.5, 0.2, 11);
  FilterByTriangles(&s.graph, 5.0);
  const auto R = AverageRotations(s.graph, RotationAveragingOptions());
  TranslationAveragingReport report;
  const auto C = AverageTranslations(s.graph, R, TranslationAveragingOptions(), &report);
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
  const auto C = AverageTranslations(s.graph, s.R, TranslationAveragingOptions());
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

// A scene seen as Strecha's are: cameras on an arc around a block of
// points that fills their images, every one aimed at the block's centre (the
// configuration where a single pair's fundamental matrix says least about
// the focal length), with a little jitter in height and aim.
struct SyntheticScene {
  std::vector<Eigen::Matrix3d> R;  // cam_from_world
  std::vector<Eigen::Vector3d> C;
  std::vector<Eigen::Vector3d> X;
};

SyntheticScene MakeScene(int cameras, int points, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  SyntheticScene s;
  for (int k = 0; k < points; ++k) s.X.emplace_back(4 * u(rng), 3 * u(rng), 3 * u(rng));
  for (int i = 0; i < cameras; ++i) {
    const double a = -0.6 + 1.2 * i / std::max(1, cameras - 1);
    const Eigen::Vector3d c(10 * std::sin(a), 0.5 * u(rng), -10 * std::cos(a));
    const Eigen::Vector3d target(0.3 * u(rng), 0.3 * u(rng), 0.3 * u(rng));
    const Eigen::Vector3d z = (target - c).normalized();
    const Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z).normalized();
    Eigen::Matrix3d R;
    R.row(0) = x;
    R.row(1) = z.cross(x);
    R.row(2) = z;
    s.R.push_back(R);
    s.C.push_back(c);
  }
  return s;
}

// Pixel observations of every point in cameras i and j with `noise_px`
// Gaussian noise; a share `outliers` of them replaced by random pixels.
CalibrationPair Observe(const SyntheticScene& s, int i, int j, const Camera& ci, const Camera& cj, double noise_px,
                        double outliers, std::mt19937& rng) {
  std::normal_distribution<double> n(0, noise_px);
  std::uniform_real_distribution<double> p(0, 1);
  CalibrationPair pair;
  pair.camera_id1 = ci.camera_id;
  pair.camera_id2 = cj.camera_id;
  for (const Eigen::Vector3d& X : s.X) {
    const Eigen::Vector3d a = s.R[i] * (X - s.C[i]), b = s.R[j] * (X - s.C[j]);
    Eigen::Vector2d xa = ci.WorldToImage(a.head<2>() / a.z()) + Eigen::Vector2d(n(rng), n(rng));
    Eigen::Vector2d xb = cj.WorldToImage(b.head<2>() / b.z()) + Eigen::Vector2d(n(rng), n(rng));
    if (p(rng) < outliers) xb = Eigen::Vector2d(p(rng) * cj.width, p(rng) * cj.height);
    pair.points1.push_back(xa);
    pair.points2.push_back(xb);
  }
  return pair;
}

TEST(ViewGraphCalibration, RecoversTheFocalLengthFromNoisyInliersAndDropsWrongPairs) {
  const SyntheticScene s = MakeScene(8, 300, 29);
  Camera truth = MakeCamera(static_cast<int>(CameraModelId::kSimpleRadial), 1024, 768, 1000.0);
  truth.camera_id = 1;
  std::mt19937 rng(31);
  std::vector<CalibrationPair> pairs;
  for (int i = 0; i < 8; ++i) {
    for (int j = i + 1; j < 8; ++j) pairs.push_back(Observe(s, i, j, truth, truth, 0.5, 0.1, rng));
  }
  // Two pairs whose "inliers" are another scene's: their geometry is wrong.
  const SyntheticScene other = MakeScene(8, 300, 37);
  for (int k : {0, 1}) {
    CalibrationPair wrong = Observe(s, k, k + 5, truth, truth, 0.7, 0.0, rng);
    wrong.points2 = Observe(other, k, k + 5, truth, truth, 0.7, 0.0, rng).points2;
    pairs.push_back(wrong);
  }
  // Pixel noise 0.5 px, 10 % wrong matches in every pair. (Across seeds of
  // this scene f lands 0.7 % at most from the truth; with neighbours only,
  // the fixating arc leaves it 1-2 % off, as pairs alone can.)
  // The start: COLMAP's default for an image without EXIF, 1.2 x 1024.
  std::map<int64_t, Camera> cameras = {{1, truth}};
  cameras.at(1).SetFocalLength(1.2 * 1024);
  const ViewGraphCalibrationReport r = CalibrateViewGraph(pairs, &cameras, ViewGraphCalibrationOptions());
  const double f = cameras.at(1).MeanFocalLength();
  std::printf("calibrated f = %.2f (true 1000), %d pairs, %d rejected, median Sampson %.3f px, %.3f s\n", f,
              r.pairs_used, r.pairs_rejected, r.median_pair_error_px, r.seconds);
  EXPECT_NEAR(f, 1000.0, 10.0);
  ASSERT_EQ(r.pair_ok.size(), pairs.size());
  for (size_t k = 0; k + 2 < pairs.size(); ++k) EXPECT_TRUE(r.pair_ok[k]) << "pair " << k;
  EXPECT_FALSE(r.pair_ok[pairs.size() - 2]);
  EXPECT_FALSE(r.pair_ok[pairs.size() - 1]);
  ASSERT_TRUE(r.focal.count(1));
  EXPECT_DOUBLE_EQ(r.focal.at(1).first, 1.2 * 1024);
}

TEST(ViewGraphCalibration, OneCameraPerImageAndAPriorThatStaysFixed) {
  const SyntheticScene s = MakeScene(6, 250, 41);
  std::map<int64_t, Camera> truth, cameras;
  for (int i = 0; i < 6; ++i) {
    Camera c = MakeCamera(static_cast<int>(CameraModelId::kSimplePinhole), 800, 600, 700.0 + 60.0 * i);
    c.camera_id = i + 1;
    truth[c.camera_id] = c;
    c.SetFocalLength(1.2 * 800);
    cameras[c.camera_id] = c;
  }
  // Camera 1 knows its focal length: it is never moved.
  cameras.at(1).prior_focal_length = true;
  cameras.at(1).SetFocalLength(700.0);
  std::mt19937 rng(43);
  std::vector<CalibrationPair> pairs;
  for (int i = 0; i < 6; ++i) {
    for (int j = i + 1; j < 6; ++j) pairs.push_back(Observe(s, i, j, truth.at(i + 1), truth.at(j + 1), 0.5, 0.05, rng));
  }
  const ViewGraphCalibrationReport r = CalibrateViewGraph(pairs, &cameras, ViewGraphCalibrationOptions());
  EXPECT_EQ(r.pairs_rejected, 0);
  EXPECT_DOUBLE_EQ(cameras.at(1).MeanFocalLength(), 700.0);
  EXPECT_FALSE(r.focal.count(1));
  for (int id = 2; id <= 6; ++id) {
    const double f = cameras.at(id).MeanFocalLength(), t = truth.at(id).MeanFocalLength();
    std::printf("camera %d: f = %.2f (true %.0f)\n", id, f, t);
    EXPECT_NEAR(f, t, 0.01 * t) << "camera " << id;
  }
}

TEST(GlobalPositioning, TracksJoinMatchesAndDropPointsSeenTwiceInOneImage) {
  ViewGraph g;
  for (int i = 1; i <= 3; ++i) g.images[i] = Image{i, "im" + std::to_string(i), 1};
  ViewGraphEdge a, b, c;
  a.image_id1 = 1, a.image_id2 = 2, a.inliers = {{0, 5}, {1, 6}, {2, 7}};
  b.image_id1 = 2, b.image_id2 = 3, b.inliers = {{5, 9}, {6, 10}};
  // Keypoints 2 and 3 of image 1 meet through image 3: that "track" sees image 1 twice.
  c.image_id1 = 1, c.image_id2 = 3, c.inliers = {{0, 9}, {3, 11}};
  g.edges = {a, b, c};
  b.inliers.push_back({7, 11});
  g.edges[1] = b;
  const std::vector<GraphTrack> tracks = BuildTracks(g, 2);
  std::set<GraphTrack> got(tracks.begin(), tracks.end());
  EXPECT_TRUE(got.count(GraphTrack{{1, 0}, {2, 5}, {3, 9}}));
  EXPECT_TRUE(got.count(GraphTrack{{1, 1}, {2, 6}, {3, 10}}));
  EXPECT_EQ(got.size(), 2u) << "the track through (1,2), (2,7), (3,11), (1,3) must be dropped";
  EXPECT_EQ(BuildTracks(g, 4).size(), 0u);
}

TEST(GlobalPositioning, RecoversCamerasAndPointsUpToASimilarity) {
  // Cameras anywhere in a box, random orientations; points in a bigger box;
  // rays with 0.1 degree noise, 5 % of the observations wrong.
  std::mt19937 rng(47);
  std::uniform_real_distribution<double> u(-1, 1), p(0, 1);
  std::map<int64_t, Eigen::Matrix3d> R;
  std::map<int64_t, Eigen::Vector3d> C;
  for (int i = 1; i <= 15; ++i) R[i] = RandomRotation(rng, M_PI), C[i] = Eigen::Vector3d(3 * u(rng), 3 * u(rng), 3 * u(rng));
  std::vector<Eigen::Vector3d> X;
  std::vector<std::vector<RayObservation>> tracks;
  for (int k = 0; k < 600; ++k) {
    X.emplace_back(8 * u(rng), 8 * u(rng), 8 * u(rng));
    std::vector<RayObservation> t;
    for (int i = 1; i <= 15; ++i) {
      if (p(rng) > 0.3) continue;
      Eigen::Vector3d ray = Noise(rng, 0.1) * (R[i] * (X.back() - C[i])).normalized();
      if (p(rng) < 0.05) ray = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
      t.push_back({i, ray});
    }
    tracks.push_back(t);
  }
  GlobalPositioningReport report;
  std::vector<Eigen::Vector3d> points;
  const auto est = PositionFromRays(R, tracks, GlobalPositioningOptions(), &points, &report);
  ASSERT_EQ(est.size(), 15u);
  std::vector<Eigen::Vector3d> e, g;
  for (const auto& [id, c] : est) e.push_back(c), g.push_back(C.at(id));
  const Similarity sim = AlignPoints(e, g);
  std::vector<double> errors, point_errors;
  for (size_t k = 0; k < e.size(); ++k) errors.push_back((sim.Apply(e[k]) - g[k]).norm());
  for (size_t k = 0; k < X.size(); ++k) {
    if (tracks[k].size() >= 2) point_errors.push_back((sim.Apply(points[k]) - X[k]).norm());
  }
  std::printf("centres: median error %.4f, max %.4f (box side 6); points: median %.4f; %d tracks, %d iterations, %.3f s\n",
              Median(errors), *std::max_element(errors.begin(), errors.end()), Median(point_errors), report.tracks_used,
              report.iterations, report.seconds);
  EXPECT_LT(Median(errors), 0.03);
  EXPECT_LT(*std::max_element(errors.begin(), errors.end()), 0.1);
  EXPECT_LT(Median(point_errors), 0.1);
}

// A view graph of the courtyard's loop (synth/courtyard.h) built from the
// true cameras: points on the four walls, the south and west walls' the half
// turns of the north and east walls', keypoints with 0.5 px noise, every pair
// with 40 common points an edge with its true pose (0.3 deg noise) and
// inliers. With `confused`, each pair about half a turn apart (5-7 of 12
// steps) instead matches its points to their copies on the opposite wall,
// with that wrong relative pose: outlier edges with many consistent inliers
// (a quarter of the points: the facade matches, the doors, signs and
// ground in front of it do not).
ViewGraph CourtyardGraph(bool confused, const std::vector<PinholeCamera>& cams, int* outlier_edges) {
  const int n = static_cast<int>(cams.size()), per_wall = 400;
  const CourtyardOptions yard;
  std::mt19937 rng(53);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> px(0, 0.5);
  std::vector<Eigen::Vector3d> X;
  for (int m = 0; m < per_wall; ++m) X.emplace_back(yard.half_length * (2 * u(rng) - 1), 0.8 - 6.5 * u(rng), yard.half_width);
  for (int m = 0; m < per_wall; ++m) X.emplace_back(yard.half_length, 0.8 - 6.5 * u(rng), yard.half_width * (2 * u(rng) - 1));
  const int half = static_cast<int>(X.size());
  for (int m = 0; m < half; ++m) X.push_back(CourtyardHalfTurn() * X[m]);  // point m's copy is m + half
  ViewGraph g;
  std::vector<std::map<int, uint32_t>> keypoint_of(n);  // point -> keypoint index, per view
  for (int i = 0; i < n; ++i) {
    const int64_t id = i + 1;
    g.images[id] = Image{id, "view" + std::to_string(i), 1};
    Keypoints& kps = g.keypoints[id];
    for (size_t p = 0; p < X.size(); ++p) {
      Eigen::Vector2d x;
      if (!cams[i].Project(X[p], &x) || x.x() < 0 || x.y() < 0 || x.x() > cams[i].width || x.y() > cams[i].height) continue;
      keypoint_of[i][static_cast<int>(p)] = static_cast<uint32_t>(kps.size());
      kps.push_back({static_cast<float>(x.x() + 0.5 + px(rng)), static_cast<float>(x.y() + 0.5 + px(rng))});
    }
  }
  g.cameras[1] = MakeCamera(static_cast<int>(CameraModelId::kPinhole), cams[0].width, cams[0].height, cams[0].fx);
  g.cameras[1].camera_id = 1;
  *outlier_edges = 0;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      const bool wrong = confused && std::abs(j - i - n / 2) <= 1;
      ViewGraphEdge e;
      e.image_id1 = i + 1, e.image_id2 = j + 1;
      for (const auto& [p, kp] : keypoint_of[i]) {
        // Without confusion the same point; confused, its copy on the opposite wall.
        if (wrong && u(rng) > 0.25) continue;
        const int q = wrong ? (p + half) % (2 * half) : p;
        const auto it = keypoint_of[j].find(q);
        if (it != keypoint_of[j].end()) e.inliers.push_back({kp, it->second});
      }
      if (e.inliers.size() < 40) continue;
      e.num_inliers = static_cast<int>(e.inliers.size());
      // The camera j is taken for: the one that projects X where j projects its copy.
      const Eigen::Matrix3d Rj = wrong ? Eigen::Matrix3d(cams[j].R * CourtyardHalfTurn()) : cams[j].R;
      e.R = Noise(rng, 0.3) * Rj * cams[i].R.transpose();
      e.t = (Noise(rng, 0.3) * (cams[j].t - e.R * cams[i].t)).normalized();
      e.config = kCalibrated;
      g.edges.push_back(e);
      *outlier_edges += wrong;
    }
  }
  return g;
}

TEST(GlobalMapper, OutlierEdgesOfARepeatedFacadeLeaveThePosesAsWithout) {
  const std::vector<PinholeCamera> cams = CourtyardCameras(12, 320, 240, 5);
  Model truth;
  for (int i = 0; i < 12; ++i) {
    ModelImage im;
    im.image_id = i + 1;
    im.name = "view" + std::to_string(i);
    const Eigen::Quaterniond q(cams[i].R);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = cams[i].t;
    truth.images[im.image_id] = im;
  }
  int outliers = 0, none = 0;
  ViewGraph clean = CourtyardGraph(false, cams, &none);
  ViewGraph fooled = CourtyardGraph(true, cams, &outliers);
  ASSERT_EQ(none, 0);
  ASSERT_GE(outliers, 10);
  GlobalMapperResult r_clean, r_fooled;
  const GraphPoses clean_poses = PoseViewGraph(&clean, GlobalMapperOptions(), &r_clean);
  testing::TempDir dir;
  WriteTextModel(truth, dir.File("gt"));
  GlobalMapperOptions probed;
  probed.ground_truth_path = dir.File("gt");
  const GraphPoses fooled_poses = PoseViewGraph(&fooled, probed, &r_fooled);
  const Model a = PosesToModel(clean, clean_poses.rotations, clean_poses.centres);
  const Model b = PosesToModel(fooled, fooled_poses.rotations, fooled_poses.centres);
  const AbsoluteErrors ea = CompareToGroundTruth(a, truth), eb = CompareToGroundTruth(b, truth);
  // Each against the other: the outliers' effect alone.
  const AbsoluteErrors between = CompareToGroundTruth(b, a);
  std::printf("%d outlier edges of %zu; without: rotation %.3f deg, centre %.3f %%; with: %.3f deg, %.3f %%; "
              "between the two: %.3f deg, %.3f %% (median), at most %.3f deg, %.3f %%\n",
              outliers, fooled.edges.size() + r_fooled.edges_rotation_outliers + r_fooled.view_graph.edges_cycles,
              Median(ea.rotation_deg), 100 * Median(ea.centre_error) / ea.scene_size, Median(eb.rotation_deg),
              100 * Median(eb.centre_error) / eb.scene_size, Median(between.rotation_deg),
              100 * Median(between.centre_error) / between.scene_size,
              *std::max_element(between.rotation_deg.begin(), between.rotation_deg.end()),
              100 * *std::max_element(between.centre_error.begin(), between.centre_error.end()) / between.scene_size);
  ASSERT_EQ(ea.registered, 12);
  ASSERT_EQ(eb.registered, 12);
  for (const AbsoluteErrors* e : {&ea, &eb}) {
    EXPECT_LT(Median(e->rotation_deg), 0.5);
    EXPECT_LT(*std::max_element(e->centre_error.begin(), e->centre_error.end()), 0.01 * e->scene_size);
  }
  // Measured: at most 0.001 deg and 0.001 % apart. From the chordal start
  // alone and without the bundle adjustment, half the loop is turned round
  // (180 deg, 43 % of the scene).
  EXPECT_LT(*std::max_element(between.rotation_deg.begin(), between.rotation_deg.end()), 0.05);
  EXPECT_LT(*std::max_element(between.centre_error.begin(), between.centre_error.end()), 0.001 * between.scene_size);
}

// Before triangulation each pair is checked against the posed model: a
// match off its epipolar lines goes, a pair with a wrong cluster goes whole,
// except the last link of an image. Four views of random points, true poses;
// pair 1-3 carries 30 matches moved 8 px across their epipolar lines (a
// cluster the pair's own geometry would bend to), pair 2-3 three moved 6 px,
// pair 1-4 (image 4's only pair) a 20 % cluster moved 8 px.
TEST(GlobalMapper, PairsContradictingThePosedModelAreLeftOutOfTriangulation) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  const double f = 800, w = 1000, h = 800;
  Model model;
  Camera camera = MakeCamera(static_cast<int>(CameraModelId::kPinhole), 1000, 800, f);
  camera.camera_id = 1;
  model.cameras[1] = camera;
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t;
  for (int i = 0; i < 4; ++i) {
    R.push_back(Eigen::AngleAxisd(0.12 * (i - 1.5), Eigen::Vector3d::UnitY()).toRotationMatrix());
    t.push_back(-R.back() * Eigen::Vector3d(0.6 * (i - 1.5), 0.05 * i, 0));
    ModelImage im;
    im.image_id = i + 1;
    im.camera_id = 1;
    im.name = "view" + std::to_string(i + 1);
    const Eigen::Quaterniond q(R.back());
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = t.back();
    model.images[im.image_id] = im;
  }
  const auto project = [&](int i, const Eigen::Vector3d& X) {
    const Eigen::Vector3d c = R[i] * X + t[i];
    return Eigen::Vector2d(f * c.x() / c.z() + w / 2, f * c.y() / c.z() + h / 2);  // COLMAP pixels
  };
  std::vector<Keypoints> keypoints(4);
  std::vector<std::vector<uint32_t>> index(4);  // point -> keypoint of each view
  for (int p = 0; p < 400; ++p) {
    const Eigen::Vector3d X(2.5 * u(rng), 1.5 * u(rng), 6 + 2 * u(rng));
    for (int i = 0; i < 4; ++i) {
      const Eigen::Vector2d x = project(i, X);
      index[i].push_back(static_cast<uint32_t>(keypoints[i].size()));
      keypoints[i].push_back({static_cast<float>(x.x()), static_cast<float>(x.y())});
    }
  }
  // Matches of points [from, to); `moved` of them get a keypoint of their own in
  // the second view, `px` pixels across the true epipolar line.
  const auto pair = [&](int i, int j, int from, int to, int moved, double px) {
    const Eigen::Matrix3d Rij = R[j] * R[i].transpose();
    const Eigen::Vector3d tij = t[j] - Rij * t[i];
    Eigen::Matrix3d K;
    K << f, 0, w / 2, 0, f, h / 2, 0, 0, 1;
    Eigen::Matrix3d tx;
    tx << 0, -tij.z(), tij.y(), tij.z(), 0, -tij.x(), -tij.y(), tij.x(), 0;
    const Eigen::Matrix3d F = K.inverse().transpose() * tx * Rij * K.inverse();
    TwoViewGeometry g;
    g.config = kCalibrated;
    for (int p = from; p < to; ++p) {
      uint32_t kj = index[j][p];
      if (p - from < moved) {
        const auto& a = keypoints[i][index[i][p]];
        const Eigen::Vector3d line = F * Eigen::Vector3d(a[0], a[1], 1);
        const Eigen::Vector2d normal = line.head<2>().normalized();
        const auto& b = keypoints[j][kj];
        kj = static_cast<uint32_t>(keypoints[j].size());
        keypoints[j].push_back({static_cast<float>(b[0] + px * normal.x()), static_cast<float>(b[1] + px * normal.y())});
      }
      g.inlier_matches.push_back({index[i][p], kj});
    }
    return g;
  };
  const std::map<std::pair<int, int>, TwoViewGeometry> geometries = {
      {{1, 2}, pair(0, 1, 0, 200, 0, 0)},
      {{1, 3}, pair(0, 2, 100, 280, 30, 8)},
      {{2, 3}, pair(1, 2, 150, 353, 3, 6)},
      {{1, 4}, pair(0, 3, 200, 300, 20, 8)}};
  const auto write = [&](Database* db) {
    db->WriteCamera(camera);
    for (int i = 0; i < 4; ++i) {
      db->WriteImage(Image{i + 1, "view" + std::to_string(i + 1), 1});
      db->WriteKeypoints(i + 1, keypoints[i]);
    }
    for (const auto& [ids, g] : geometries) db->WriteTwoViewGeometry(ids.first, ids.second, g);
  };
  testing::TempDir dir;
  Database db(dir.File("db.db"));
  write(&db);

  const ModelCheckReport r = CheckPairsAgainstModel(&db, model, ModelCheckOptions());
  EXPECT_EQ(r.pairs, 4);
  EXPECT_EQ(r.inliers, 200 + 180 + 203 + 100);
  EXPECT_EQ(r.pairs_left_out, 1);
  ASSERT_EQ(r.pairs_left_out_names.size(), 1u);
  EXPECT_EQ(r.pairs_left_out_names[0], "view1 - view3 (17 %)");
  EXPECT_EQ(db.ReadTwoViewGeometry(1, 2).inlier_matches.size(), 200u);
  EXPECT_EQ(db.ReadTwoViewGeometry(1, 3).inlier_matches.size(), 0u);
  EXPECT_EQ(db.ReadTwoViewGeometry(2, 3).inlier_matches.size(), 200u);
  // Image 4's only pair stays, without its cluster.
  const FeatureMatches kept = db.ReadTwoViewGeometry(1, 4).inlier_matches;
  EXPECT_EQ(kept, FeatureMatches(geometries.at({1, 4}).inlier_matches.begin() + 20,
                                 geometries.at({1, 4}).inlier_matches.end()));
  EXPECT_EQ(r.inliers_left_out, 180 + 3 + 20);
  // 1: no pair left out whole.
  ModelCheckOptions lenient;
  lenient.pair_max_off_share = 1;
  Database db2(dir.File("db2.db"));
  write(&db2);
  EXPECT_EQ(CheckPairsAgainstModel(&db2, model, lenient).pairs_left_out, 0);
  EXPECT_EQ(db2.ReadTwoViewGeometry(1, 3).inlier_matches.size(), 150u);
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
