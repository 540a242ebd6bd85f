#include "matcher/refinement.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <set>
#include <ATen/Parallel.h>

#include "matcher/anchors.h"
#include "matcher/guided.h"
#include "matcher/keypoint_adjustment.h"
#include "sfm/keypoint_merging.h"
#include "tests/support/test_scene.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"
#include "util/image_io.h"
#include "tests/support/texture.h"

namespace rgm {
namespace {

using testing::GridPoints;
using testing::Texture;

TEST(Refinement, RecoversAKnownSubPixelShift) {
  const Texture texture(3);
  const cv::Point2d shift(3.37, -1.61);  // B(p + shift) = A(p)
  const RefinementImage a(texture.Render(320, 240, [](cv::Point2d p) { return p; }), 2);
  const RefinementImage b(texture.Render(320, 240, [&](cv::Point2d p) { return p - shift; }), 2);
  const auto p = GridPoints(320, 240, 40, 20);
  std::vector<cv::Point2f> q0;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> noise(-2.5f, 2.5f);
  for (const auto& x : p) q0.emplace_back(x.x + shift.x + noise(rng), x.y + shift.y + noise(rng));
  const auto r = RefinePoints(a, b, p, q0, {}, RefinementOptions());
  double worst = 0;
  int ok = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    if (!r[i].ok) continue;
    ++ok;
    worst = std::max(worst, std::hypot(r[i].x - (p[i].x + shift.x), r[i].y - (p[i].y + shift.y)));
  }
  EXPECT_EQ(ok, static_cast<int>(p.size()));
  EXPECT_LT(worst, 0.05);
}

TEST(Refinement, AffineWindowsFollowZoomAndRotation) {
  // B is A zoomed 1.6x and rotated 35 degrees about a point: square windows
  // do not match, windows warped by the known Jacobian do.
  const Texture texture(4);
  const double s = 1.6, t = 35 * M_PI / 180;
  const cv::Matx22d m(s * std::cos(t), -s * std::sin(t), s * std::sin(t), s * std::cos(t));
  const cv::Point2d c(160, 120);
  const auto to_b = [&](cv::Point2f p) {
    const cv::Vec2d v = m * cv::Vec2d(p.x - c.x, p.y - c.y);
    return cv::Point2f(static_cast<float>(c.x + v[0]), static_cast<float>(c.y + v[1]));
  };
  const cv::Matx22d mi = m.inv();
  const RefinementImage a(texture.Render(320, 240, [](cv::Point2d p) { return p; }), 2);
  const RefinementImage b(texture.Render(320, 240, [&](cv::Point2d p) {
    const cv::Vec2d v = mi * cv::Vec2d(p.x - c.x, p.y - c.y);
    return cv::Point2d(c.x + v[0], c.y + v[1]);
  }), 2);
  std::vector<cv::Point2f> p, q0;
  for (const auto& x : GridPoints(320, 240, 90, 12)) {
    p.push_back(x);
    q0.push_back(to_b(x) + cv::Point2f(1.5f, -1.0f));
  }
  const std::vector<cv::Matx22f> jac(p.size(), cv::Matx22f(m(0, 0), m(0, 1), m(1, 0), m(1, 1)));
  const auto warped = RefinePoints(a, b, p, q0, jac, RefinementOptions());
  const auto square = RefinePoints(a, b, p, q0, {}, RefinementOptions());
  int ok = 0, ok_square = 0;
  double worst = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    ok_square += square[i].ok;
    if (!warped[i].ok) continue;
    ++ok;
    const cv::Point2f truth = to_b(p[i]);
    worst = std::max(worst, static_cast<double>(std::hypot(warped[i].x - truth.x, warped[i].y - truth.y)));
  }
  EXPECT_GE(ok, static_cast<int>(0.9 * p.size()));
  // In B's pixels, 1.6x A's: 0.1 px here is 0.06 px of A.
  EXPECT_LT(worst, 0.1);
  EXPECT_LT(ok_square, ok / 4) << "square windows should fail their checks under this warp";
}

// The window sums with AVX2 (the default where the CPU has it) give the
// scalar path's results up to float rounding, and the threads change nothing.
TEST(Refinement, VectorSumsAndThreadsGiveTheSameResults) {
  const Texture texture(6);
  const double s = 1.3, t = 20 * M_PI / 180;
  const cv::Matx22d m(s * std::cos(t), -s * std::sin(t), s * std::sin(t), s * std::cos(t));
  const cv::Matx22d mi = m.inv();
  const cv::Point2d c(150, 110);
  const RefinementImage a(texture.Render(300, 220, [](cv::Point2d p) { return p; }), 2);
  const RefinementImage b(texture.Render(300, 220, [&](cv::Point2d p) {
    const cv::Vec2d v = mi * cv::Vec2d(p.x - c.x, p.y - c.y);
    return cv::Point2d(c.x + v[0], c.y + v[1]);
  }), 2);
  std::vector<cv::Point2f> p, q0;
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> noise(-3.0f, 3.0f);
  // Points over the whole image: windows inside B (the vector path) and
  // across its border (clamped samples).
  for (const auto& x : GridPoints(300, 220, 4, 7)) {
    const cv::Vec2d v = m * cv::Vec2d(x.x - c.x, x.y - c.y);
    p.push_back(x);
    q0.emplace_back(static_cast<float>(c.x + v[0]) + noise(rng), static_cast<float>(c.y + v[1]) + noise(rng));
  }
  const std::vector<cv::Matx22f> jac(p.size(), cv::Matx22f(m(0, 0), m(0, 1), m(1, 0), m(1, 1)));
  const int threads = at::get_num_threads();
  at::set_num_threads(1);
  SetVectorRefinement(false);
  const auto scalar = RefinePoints(a, b, p, q0, jac, RefinementOptions());
  SetVectorRefinement(true);
  const auto vector_one = RefinePoints(a, b, p, q0, jac, RefinementOptions());
  at::set_num_threads(2);
  const auto vector_two = RefinePoints(a, b, p, q0, jac, RefinementOptions());
  at::set_num_threads(threads);
  int ok = 0, same_flag = 0;
  double worst = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    EXPECT_EQ(vector_one[i].ok, vector_two[i].ok);
    EXPECT_EQ(vector_one[i].x, vector_two[i].x);
    EXPECT_EQ(vector_one[i].y, vector_two[i].y);
    same_flag += scalar[i].ok == vector_one[i].ok;
    if (!scalar[i].ok || !vector_one[i].ok) continue;
    ++ok;
    worst = std::max(worst, static_cast<double>(std::hypot(scalar[i].x - vector_one[i].x, scalar[i].y - vector_one[i].y)));
    EXPECT_NEAR(scalar[i].ncc, vector_one[i].ncc, 1e-4);
  }
  EXPECT_GE(ok, static_cast<int>(0.5 * p.size()));
  EXPECT_GE(same_flag, static_cast<int>(p.size()) - 2);
  EXPECT_LT(worst, 1e-3);
  if (!VectorRefinementAvailable()) GTEST_SKIP() << "no AVX2 here: the scalar path was compared with itself";
}

TEST(Refinement, RejectsASeedThirtyPixelsOff) {
  const Texture texture(6);
  const RefinementImage a(texture.Render(320, 240, [](cv::Point2d p) { return p; }), 2);
  const RefinementImage b(texture.Render(320, 240, [](cv::Point2d p) { return p; }), 2);
  const auto p = GridPoints(320, 240, 60, 25);
  std::vector<cv::Point2f> q0;
  for (const auto& x : p) q0.emplace_back(x.x + 30.0f, x.y);
  const auto r = RefinePoints(a, b, p, q0, {}, RefinementOptions());
  int accepted = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    if (r[i].ok) {
      ++accepted;
      ADD_FAILURE() << "accepted at (" << r[i].x << ", " << r[i].y << ") for (" << p[i].x << ", " << p[i].y << ")";
    }
  }
  EXPECT_EQ(accepted, 0);
}

TEST(Refinement, GivingUpEarlyKeepsWhatRefinesAndTheSamePositions) {
  // B: A's texture shifted on its right half; on its left, the texture
  // stretched and moved, so that the seeds land on unrelated windows.
  const Texture texture(6);
  const cv::Point2f shift(2.4f, -1.7f);
  const RefinementImage a(texture.Render(320, 240, [](cv::Point2d p) { return p; }), 2);
  const RefinementImage b(texture.Render(320, 240, [&](cv::Point2d p) {
    return p.x >= 160 ? cv::Point2d(p.x - shift.x, p.y - shift.y) : cv::Point2d(p.x * 1.1 + 40, p.y);
  }), 2);
  std::vector<cv::Point2f> p, q0;
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> noise(-3.0f, 3.0f);
  for (const auto& x : GridPoints(320, 240, 16, 9)) {
    p.push_back(x);
    q0.emplace_back(x.x + shift.x + noise(rng), x.y + shift.y + noise(rng));
  }
  RefinementOptions never;
  never.give_up_after = never.max_iterations + 1;
  const RefinementOptions shipped;
  ASSERT_LE(shipped.give_up_after, shipped.max_iterations);
  const auto full = RefinePoints(a, b, p, q0, {}, never);
  const auto early = RefinePoints(a, b, p, q0, {}, shipped);
  int kept_right = 0, full_right = 0, wrong_left = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    if (early[i].ok) {
      // Giving up only removes points: a point it keeps is refined exactly as before.
      ASSERT_TRUE(full[i].ok) << i;
      EXPECT_EQ(early[i].x, full[i].x);
      EXPECT_EQ(early[i].y, full[i].y);
    }
    const bool right = q0[i].x >= 176;  // well inside B's shifted half
    if (right) {
      full_right += full[i].ok;
      kept_right += early[i].ok;
    } else if (q0[i].x < 144) {
      wrong_left += early[i].ok;
    }
  }
  EXPECT_GT(full_right, 100);
  EXPECT_GE(kept_right, full_right - 1);
  EXPECT_EQ(wrong_left, 0);
}

TEST(Refinement, FlatWindowsAreRejected) {
  const cv::Mat flat(120, 160, CV_8UC1, cv::Scalar(90));
  const RefinementImage a(flat, 2), b(flat, 2);
  const auto r = RefinePoints(a, b, {{80.f, 60.f}}, {{81.f, 60.f}}, {}, RefinementOptions());
  EXPECT_FALSE(r[0].ok);
}

TEST(Refinement, CorrespondencesKeepOrDropFailures) {
  const Texture texture(8);
  const RefinementImage a(texture.Render(200, 160, [](cv::Point2d p) { return p; }), 2);
  const RefinementImage b(texture.Render(200, 160, [](cv::Point2d p) { return p - cv::Point2d(2, 0); }), 2);
  const cv::Mat flow(160, 200, CV_32FC2, cv::Scalar(2, 0));
  // One good seed (1 px off), one hopeless (40 px off).
  const std::vector<Correspondence> input = {{100.5f, 80.5f, 103.5f, 80.5f, 0.9f}, {60.5f, 60.5f, 102.5f, 60.5f, 0.8f}};
  RefinementOptions o;
  auto dropped = input;
  const RefinementStats s = RefineCorrespondences(a, b, flow, o, &dropped);
  EXPECT_EQ(s.input, 2);
  EXPECT_EQ(s.refined, 1);
  ASSERT_EQ(dropped.size(), 1u);
  EXPECT_NEAR(dropped[0].x2, 102.5f, 0.05f);
  EXPECT_GT(dropped[0].score, 0.8f);
  o.keep_unrefined = true;
  auto kept = input;
  RefineCorrespondences(a, b, flow, o, &kept);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_FLOAT_EQ(kept[1].x2, 102.5f);
  EXPECT_FLOAT_EQ(kept[1].score, 0.8f * static_cast<float>(o.unrefined_score_factor));
}

TEST(Refinement, FlowJacobianOfAnAffineFlow) {
  cv::Mat flow(100, 120, CV_32FC2);
  for (int i = 0; i < 100; ++i) {
    for (int j = 0; j < 120; ++j) flow.at<cv::Vec2f>(i, j) = cv::Vec2f(0.2f * j - 0.1f * i + 3, 0.05f * j + 0.3f * i);
  }
  const cv::Matx22f jac = FlowJacobian(flow, 60, 50, 10);
  EXPECT_NEAR(jac(0, 0), 1.2f, 1e-4);
  EXPECT_NEAR(jac(0, 1), -0.1f, 1e-4);
  EXPECT_NEAR(jac(1, 0), 0.05f, 1e-4);
  EXPECT_NEAR(jac(1, 1), 1.3f, 1e-4);
}

// Three rendered views, exact flows: each physical point seen in all three
// must end as one keypoint per image, the same in every pair (a closed
// triangle of matches), and the tracks are long.

}  // namespace
}  // namespace rgm
