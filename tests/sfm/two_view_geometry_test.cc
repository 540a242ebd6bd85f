#include "sfm/two_view_geometry.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <random>

#include "sfm/metrics.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

struct TwoViews {
  Camera c1, c2;
  Keypoints k1, k2;
  FeatureMatches matches;
  Eigen::Matrix3d R;  // cam2_from_cam1
  Eigen::Vector3d t;
};

// Points in front of camera 1 (on a plane z = 5 when planar), camera 2 at
// rotation R and centre C; `outliers` of the matches are random.
TwoViews MakeTwoViews(bool planar, bool rotation_only, double outliers, bool prior_focal, uint32_t seed = 3) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> noise(0, 0.3);
  TwoViews v;
  v.c1 = MakeCamera(0, 800, 600, 700);
  v.c2 = v.c1;
  v.c1.prior_focal_length = v.c2.prior_focal_length = prior_focal;
  v.R = Eigen::AngleAxisd(0.15, Eigen::Vector3d(0.2, 1, 0.1).normalized()).toRotationMatrix();
  const Eigen::Vector3d centre = rotation_only ? Eigen::Vector3d::Zero() : Eigen::Vector3d(1.0, 0.1, 0.2);
  v.t = -v.R * centre;
  const int n = 400;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d X = planar ? Eigen::Vector3d(3 * u(rng), 2 * u(rng), 5.0)
                                     : Eigen::Vector3d(3 * u(rng), 2 * u(rng), 4.0 + 3.0 * (u(rng) + 1));
    const Eigen::Vector3d x2 = v.R * X + v.t;
    auto px = [&](const Eigen::Vector3d& x) {
      return std::array<float, 2>{static_cast<float>(700 * x.x() / x.z() + 400 + noise(rng)),
                                  static_cast<float>(700 * x.y() / x.z() + 300 + noise(rng))};
    };
    v.k1.push_back(px(X));
    v.k2.push_back(px(x2));
  }
  for (int i = 0; i < n; ++i) {
    const bool outlier = std::uniform_real_distribution<double>(0, 1)(rng) < outliers;
    v.matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(outlier ? rng() % n : i)});
  }
  return v;
}

int TrueInliers(const TwoViews& v, const FeatureMatches& m) {
  int n = 0;
  for (const auto& x : m) n += x[0] == x[1] ? 1 : 0;
  return n;
}

TEST(TwoViewGeometry, CalibratedPairGivesEssentialInliersAndPose) {
  const TwoViews v = MakeTwoViews(false, false, 0.3, true);
  const TwoViewGeometry g = EstimateTwoViewGeometry(v.c1, v.k1, v.c2, v.k2, v.matches, {});
  EXPECT_EQ(g.config, kCalibrated);
  const int correct = TrueInliers(v, g.inlier_matches);
  EXPECT_GT(correct, 250);
  EXPECT_LT(static_cast<int>(g.inlier_matches.size()) - correct, 10);  // few outliers accepted
  const Eigen::Matrix3d R = Eigen::Quaterniond(g.qvec[0], g.qvec[1], g.qvec[2], g.qvec[3]).toRotationMatrix();
  double rotation_error = 0, translation_error = 0;
  RelativePoseError(R, g.tvec, v.R, v.t, &rotation_error, &translation_error);
  EXPECT_LT(rotation_error, 0.2);
  EXPECT_LT(translation_error, 2.0);
}

TEST(TwoViewGeometry, WithoutPriorFocalLengthItIsUncalibrated) {
  const TwoViews v = MakeTwoViews(false, false, 0.3, false);
  const TwoViewGeometry g = EstimateTwoViewGeometry(v.c1, v.k1, v.c2, v.k2, v.matches, {});
  EXPECT_EQ(g.config, kUncalibrated);
  EXPECT_GT(TrueInliers(v, g.inlier_matches), 250);
}

TEST(TwoViewGeometry, PlanarSceneAndPureRotation) {
  const TwoViews planar = MakeTwoViews(true, false, 0.2, true);
  EXPECT_EQ(EstimateTwoViewGeometry(planar.c1, planar.k1, planar.c2, planar.k2, planar.matches, {}).config, kPlanar);
  const TwoViews rotation = MakeTwoViews(false, true, 0.2, true);
  const int config = EstimateTwoViewGeometry(rotation.c1, rotation.k1, rotation.c2, rotation.k2, rotation.matches, {}).config;
  EXPECT_EQ(config, kPanoramic);
  TwoViewGeometryOptions no_pose;
  no_pose.compute_relative_pose = false;  // COLMAP 3.8's default: left undecided
  EXPECT_EQ(EstimateTwoViewGeometry(planar.c1, planar.k1, planar.c2, planar.k2, planar.matches, no_pose).config,
            kPlanarOrPanoramic);
}

TEST(TwoViewGeometry, TooFewOrRandomMatchesAreDegenerate) {
  TwoViews v = MakeTwoViews(false, false, 1.0, true);  // all outliers
  v.matches.resize(25);
  EXPECT_EQ(EstimateTwoViewGeometry(v.c1, v.k1, v.c2, v.k2, v.matches, {}).config, kDegenerate);
  v.matches.resize(10);
  const TwoViewGeometry g = EstimateTwoViewGeometry(v.c1, v.k1, v.c2, v.k2, v.matches, {});
  EXPECT_EQ(g.config, kDegenerate);
  EXPECT_TRUE(g.inlier_matches.empty());
}

// The same raw matches verified by colmap matches_importer (raw): inlier
// counts within a few percent of ours, the same configuration.
TEST(TwoViewGeometry, InlierCountsComparableToColmapMatchesImporter) {
  testing::TempDir dir;
  for (const bool prior : {false, true}) {
    const std::string db_path = dir.File(prior ? "calibrated.db" : "uncalibrated.db");
    const TwoViews v = MakeTwoViews(false, false, 0.3, prior, 11);
    {
      Database db(db_path);
      Camera c = v.c1;
      const int64_t cam = db.WriteCamera(c);
      const int64_t a = db.WriteImage({-1, "a.png", cam}), b = db.WriteImage({-1, "b.png", cam});
      db.WriteKeypoints(a, v.k1);
      db.WriteKeypoints(b, v.k2);
    }
    {
      std::ofstream f(dir.File("raw.txt"));
      f << "a.png b.png\n";
      for (const auto& m : v.matches) f << m[0] << " " << m[1] << "\n";
      f << "\n";
    }
    const auto r = testing::RunCommand("QT_QPA_PLATFORM=offscreen colmap matches_importer --database_path " + db_path +
                                       " --match_list_path " + dir.File("raw.txt") +
                                       " --match_type raw --SiftMatching.use_gpu 0");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    Database db(db_path);
    const TwoViewGeometry theirs = db.ReadTwoViewGeometry(1, 2);
    ASSERT_GT(theirs.inlier_matches.size(), 0u);
    const TwoViewGeometry ours = EstimateTwoViewGeometry(v.c1, v.k1, v.c2, v.k2, v.matches, {});
    const double ratio = static_cast<double>(ours.inlier_matches.size()) / theirs.inlier_matches.size();
    std::printf("prior_focal=%d: colmap %zu inliers (config %d), rgm %zu inliers (config %d)\n", prior,
                theirs.inlier_matches.size(), theirs.config, ours.inlier_matches.size(), ours.config);
    EXPECT_GT(ratio, 0.95);
    EXPECT_LT(ratio, 1.05);
    EXPECT_EQ(ours.config == kUncalibrated, theirs.config == kUncalibrated);
  }
}

}  // namespace
}  // namespace rgm
