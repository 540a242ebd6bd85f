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

namespace rgm {
namespace {

// A texture known everywhere: a sum of many random sinusoids (periods 5-30
// px, so no window repeats nearby), and a shifted or warped copy is exact,
// not interpolated.
struct Texture {
  explicit Texture(uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> angle(0, 2 * M_PI), period(5, 30), amplitude(3, 7);
    for (int k = 0; k < 96; ++k) {
      const double t = angle(rng), w = 2 * M_PI / period(rng);
      waves.push_back({w * std::cos(t), w * std::sin(t), angle(rng), amplitude(rng)});
    }
  }
  double operator()(double x, double y) const {
    double v = 128;
    for (const auto& w : waves) v += w[3] * std::sin(w[0] * x + w[1] * y + w[2]);
    return v;
  }
  // 8-bit image whose pixel (i, j) holds the texture at warp(j, i).
  template <typename Warp>
  cv::Mat Render(int width, int height, Warp warp) const {
    cv::Mat out(height, width, CV_8UC1);
    for (int i = 0; i < height; ++i) {
      for (int j = 0; j < width; ++j) {
        const cv::Point2d s = warp(cv::Point2d(j, i));
        out.at<uint8_t>(i, j) = cv::saturate_cast<uint8_t>((*this)(s.x, s.y));
      }
    }
    return out;
  }
  std::vector<std::array<double, 4>> waves;
};

// Points on a grid inside the image, away from its border.
std::vector<cv::Point2f> GridPoints(int width, int height, int margin, int step) {
  std::vector<cv::Point2f> p;
  for (int y = margin; y < height - margin; y += step) {
    for (int x = margin; x < width - margin; x += step) p.emplace_back(x + 0.3f, y + 0.6f);
  }
  return p;
}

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
TEST(Anchors, OneKeypointPerPhysicalPointAcrossThreeViews) {
  AnchorOptions anchor_options;
  anchor_options.min_certainty = 0.5;  // callers resolve -1 (the matcher's threshold) first
  testing::TempDir dir;
  const auto cameras = ArcCameras(3, 480, 360, 5.0, 20.0, 1.0);
  const testing::SyntheticDataset data = testing::RenderDataset(TestScene(7), cameras, dir.File("images"));
  testing::GroundTruthMatcher matcher(&data);
  std::vector<RefinementImage> images;
  std::vector<AnchorPoints> anchors;
  for (const std::string& name : data.names) {
    images.emplace_back(ReadImage(dir.File("images/" + name)), 2);
    anchors.push_back(DetectAnchors(images.back(), anchor_options));
    EXPECT_GT(anchors.back().size(), 300u);
  }
  std::vector<PairCorrespondences> pairs;
  for (int i = 0; i < 3; ++i) {
    for (int j = i + 1; j < 3; ++j) {
      const DenseMatch dense = matcher.Match({data.names[i], ReadImage(dir.File("images/" + data.names[i]))},
                                             {data.names[j], ReadImage(dir.File("images/" + data.names[j]))});
      AnchorMatchStats stats;
      pairs.push_back({i, j, MatchAnchors(dense, anchors[i], anchors[j], images[i], images[j], anchor_options,
                                          RefinementOptions(), &stats)});
      EXPECT_GT(pairs.back().matches.size(), 100u);
    }
  }
  const MergedMatches merged = MergeCorrespondences(3, pairs, KeypointMergeOptions(), &anchors);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(merged.keypoints[i], anchors[i]) << "anchors are the keypoints";
  // Keypoint of image 0 -> image 1 -> image 2 closes on 0 -> 2.
  std::map<uint32_t, uint32_t> m01, m12, m02;
  for (const auto& m : merged.pairs[0].matches) m01[m[0]] = m[1];
  for (const auto& m : merged.pairs[1].matches) m02[m[0]] = m[1];
  for (const auto& m : merged.pairs[2].matches) m12[m[0]] = m[1];
  int closed = 0, open = 0;
  for (const auto& [k0, k1] : m01) {
    const auto a = m12.find(k1), b = m02.find(k0);
    if (a == m12.end() || b == m02.end()) continue;
    (a->second == b->second ? closed : open)++;
  }
  std::printf("triangles: %d closed, %d open\n", closed, open);
  EXPECT_GT(closed, 100);
  EXPECT_LT(open, closed / 20 + 1);
  // Every closed triangle is a track of length 3 (points seen in two views
  // only make tracks of 2).
  const TrackStats tracks = ComputeTrackStats(merged.keypoints, merged.pairs);
  EXPECT_GT(tracks.mean_length, 2.3);

  // Keypoint adjustment moves the keypoints of every track onto one
  // physical point: the matches then agree with the exact flows better than
  // the corners detected in each image do.
  const auto median_error = [&](const std::vector<AnchorPoints>& keypoints) {
    std::vector<double> errors;
    for (size_t p = 0; p < merged.pairs.size(); ++p) {
      const int i = merged.pairs[p].image1, j = merged.pairs[p].image2;
      const DenseMatch dense = matcher.Match({data.names[i], ReadImage(dir.File("images/" + data.names[i]))},
                                             {data.names[j], ReadImage(dir.File("images/" + data.names[j]))});
      for (const auto& m : merged.pairs[p].matches) {
        const auto& a = keypoints[i][m[0]];
        const auto& b = keypoints[j][m[1]];
        const int x = static_cast<int>(std::lround(a[0] - 0.5f)), y = static_cast<int>(std::lround(a[1] - 0.5f));
        const cv::Vec2f f = dense.flow_ab.at<cv::Vec2f>(y, x);
        // The flow at the nearest pixel, carried to the sub-pixel position (locally constant).
        errors.push_back(std::hypot(a[0] + f[0] - b[0], a[1] + f[1] - b[1]));
      }
    }
    std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
    return errors[errors.size() / 2];
  };
  std::vector<KeypointPairMatches> keypoint_pairs;
  for (const auto& p : merged.pairs) keypoint_pairs.push_back({p.image1, p.image2, p.matches});
  std::vector<AnchorPoints> adjusted = merged.keypoints;
  const KeypointAdjustmentStats adjustment = AdjustKeypoints(
      keypoint_pairs, [&](int i) { return std::make_shared<const RefinementImage>(images[i]); }, RefinementOptions(),
      KeypointAdjustmentOptions(), &adjusted);
  const double before = median_error(merged.keypoints), after = median_error(adjusted);
  std::printf("adjustment: %lld of %lld observations moved; median error to the exact flow %.3f -> %.3f px\n",
              static_cast<long long>(adjustment.moved), static_cast<long long>(adjustment.observations), before, after);
  EXPECT_GT(adjustment.moved, adjustment.observations / 2);
  EXPECT_LT(after, 0.6 * before);
}

// Image B's anchors that A's look-up already reached (its backward check
// refined them back into A) are not looked up again from B.
TEST(Anchors, AnchorsReachedFromTheFirstImageAreNotLookedUpAgain) {
  AnchorOptions anchor_options;
  anchor_options.min_certainty = 0.5;
  testing::TempDir dir;
  const testing::SyntheticDataset data =
      testing::RenderDataset(TestScene(7), ArcCameras(2, 480, 360, 5.0, 10.0, 1.0), dir.File("images"));
  testing::GroundTruthMatcher matcher(&data);
  const cv::Mat pixels_a = ReadImage(dir.File("images/" + data.names[0]));
  const cv::Mat pixels_b = ReadImage(dir.File("images/" + data.names[1]));
  const RefinementImage a(pixels_a, 2), b(pixels_b, 2);
  const AnchorPoints anchors_a = DetectAnchors(a, anchor_options), anchors_b = DetectAnchors(b, anchor_options);
  const DenseMatch dense = matcher.Match({data.names[0], pixels_a}, {data.names[1], pixels_b});
  AnchorMatchStats stats;
  const auto matches = MatchAnchors(dense, anchors_a, anchors_b, a, b, anchor_options, RefinementOptions(), &stats);
  ASSERT_GT(matches.size(), 300u);
  // Each match's anchor of B reached from A costs no second look-up: both
  // directions looked up in full would be about twice the matches more.
  const size_t total = anchors_a.size() + anchors_b.size();
  std::printf("looked up %ld of %zu anchors, %zu matches\n", static_cast<long>(stats.looked_up), total, matches.size());
  EXPECT_LE(stats.looked_up + static_cast<int64_t>(matches.size()) / 2, static_cast<int64_t>(total));
  // Matches stay one-to-one.
  std::set<std::pair<float, float>> ends_a, ends_b;
  for (const Correspondence& c : matches) {
    EXPECT_TRUE(ends_a.insert({c.x1, c.y1}).second);
    EXPECT_TRUE(ends_b.insert({c.x2, c.y2}).second);
  }
}

// A track joined to a second keypoint of one image (a neighbouring corner
// matched in one pair) is still adjusted: the conflicting match is left out
// of the track, not the whole track dropped.
TEST(KeypointAdjustment, TracksWithAConflictingMatchAreStillAdjusted) {
  const Texture texture(11);
  const int w = 200, h = 160;
  const std::array<cv::Point2d, 3> shift = {cv::Point2d(0, 0), cv::Point2d(5, 3), cv::Point2d(-4, 6)};
  std::vector<std::shared_ptr<const RefinementImage>> images;
  for (const auto& d : shift) {
    images.push_back(std::make_shared<const RefinementImage>(
        texture.Render(w, h, [&](const cv::Point2d& p) { return p + d; }), 1));
  }
  // Texture point s is at s - shift[k] in image k (original pixels); the
  // keypoints of images 1 and 2 sit off it by a detector's error, image 0
  // has a second corner 3 px from each point.
  const std::vector<cv::Point2f> points = GridPoints(w, h, 30, 12);
  const std::array<cv::Point2d, 3> error = {cv::Point2d(0, 0), cv::Point2d(1.2, 0.3), cv::Point2d(-0.3, -0.5)};
  std::vector<AnchorPoints> keypoints(3);
  for (int k = 0; k < 3; ++k) {
    for (const auto& s : points) {
      const cv::Point2d q = cv::Point2d(s) - shift[k] + error[k];
      keypoints[k].push_back({ToColmapPixel(static_cast<float>(q.x)), ToColmapPixel(static_cast<float>(q.y))});
    }
  }
  const uint32_t n = static_cast<uint32_t>(points.size());
  for (uint32_t i = 0; i < n; ++i) keypoints[0].push_back({keypoints[0][i][0] + 3, keypoints[0][i][1]});
  std::vector<KeypointPairMatches> pairs = {{0, 1, {}}, {0, 2, {}}, {1, 2, {}}};
  for (uint32_t i = 0; i < n; ++i) {
    for (auto& p : pairs) p.matches.push_back({i, i});
    pairs[0].matches.push_back({n + i, i});  // image 0's second corner, also matched to image 1's keypoint
  }
  const auto spread = [&](const std::vector<AnchorPoints>& kp) {  // mean distance of a track's points, texture px
    double sum = 0;
    for (uint32_t i = 0; i < n; ++i) {
      const auto at = [&](int k) {
        return cv::Point2d(FromColmapPixel(kp[k][i][0]), FromColmapPixel(kp[k][i][1])) + shift[k];
      };
      sum += cv::norm(at(1) - at(0)) + cv::norm(at(2) - at(0)) + cv::norm(at(2) - at(1));
    }
    return sum / (3 * n);
  };
  std::vector<AnchorPoints> adjusted = keypoints;
  const KeypointAdjustmentStats stats = AdjustKeypoints(
      pairs, [&](int i) { return images[i]; }, RefinementOptions(), KeypointAdjustmentOptions(), &adjusted);
  EXPECT_EQ(stats.tracks, static_cast<int64_t>(n));  // one per point; the second corners join none
  EXPECT_EQ(stats.observations, static_cast<int64_t>(2 * n));
  EXPECT_GT(stats.moved, static_cast<int64_t>(2 * n * 9 / 10));
  const double before = spread(keypoints), after = spread(adjusted);
  std::printf("conflicting tracks: %lld of %lld observations moved; spread %.3f -> %.3f px\n",
              static_cast<long long>(stats.moved), static_cast<long long>(stats.observations), before, after);
  EXPECT_GT(before, 1.0);
  EXPECT_LT(after, 0.1);
  for (uint32_t i = n; i < 2 * n; ++i) EXPECT_EQ(adjusted[0][i], keypoints[0][i]);  // left where detected
}

// After adjustment, a match whose second keypoint is a neighbouring corner
// (2.5 px off the point, where adjustment could not move it) is dropped by
// the re-check; the matches on their point stay.
TEST(KeypointAdjustment, ReCheckDropsMatchesToANeighbouringCorner) {
  const Texture texture(12);
  const int w = 200, h = 160;
  const cv::Point2d shift(6, -4);
  const auto a = std::make_shared<const RefinementImage>(texture.Render(w, h, [](const cv::Point2d& p) { return p; }), 1);
  const auto b = std::make_shared<const RefinementImage>(
      texture.Render(w, h, [&](const cv::Point2d& p) { return p + shift; }), 1);
  const std::vector<cv::Point2f> points = GridPoints(w, h, 30, 10);
  std::vector<AnchorPoints> keypoints(2);
  KeypointPairMatches pair{0, 1, {}};
  std::vector<bool> off;
  for (size_t i = 0; i < points.size(); ++i) {
    const bool wrong = i % 5 == 0;
    const cv::Point2d q = cv::Point2d(points[i]) - shift + (wrong ? cv::Point2d(2.0, 1.5) : cv::Point2d(0.1, -0.1));
    keypoints[0].push_back({ToColmapPixel(points[i].x), ToColmapPixel(points[i].y)});
    keypoints[1].push_back({ToColmapPixel(static_cast<float>(q.x)), ToColmapPixel(static_cast<float>(q.y))});
    pair.matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(i)});
    off.push_back(wrong);
  }
  std::vector<KeypointPairMatches> pairs = {pair};
  KeypointAdjustmentOptions options;
  options.max_match_error = 1.0;
  const std::vector<std::shared_ptr<const RefinementImage>> images = {a, b};
  const int64_t dropped = DropInconsistentMatches(&pairs, [&](int i) { return images[i]; }, RefinementOptions(),
                                                  options, keypoints);
  const int64_t wrong = std::count(off.begin(), off.end(), true);
  EXPECT_EQ(dropped, wrong);
  ASSERT_EQ(pairs[0].matches.size(), points.size() - static_cast<size_t>(wrong));
  for (const auto& m : pairs[0].matches) EXPECT_FALSE(off[m[0]]) << "match " << m[0] << " is 2.5 px off";
}

// Chains through third images propose what a pair's own matches miss, in
// whichever order the pairs are stored; a pair's own matches are not
// proposed again.
TEST(Guided, ProposalsFollowChainsThroughThirdImages) {
  // Image 0's point (10, 10) is (20, 20) in image 1 and (30, 30) in image 2.
  const std::vector<std::pair<int, int>> pairs = {{0, 1}, {2, 1}, {0, 2}};
  std::vector<std::vector<Correspondence>> matches(3);
  matches[0] = {{10.5f, 10.5f, 20.5f, 20.5f, 0.9f}, {40.5f, 40.5f, 50.5f, 50.5f, 0.8f}};
  matches[1] = {{30.5f, 30.5f, 20.5f, 20.5f, 0.5f}, {60.5f, 60.5f, 50.5f, 50.5f, 0.7f}};
  matches[2] = {{40.5f, 40.5f, 60.5f, 60.5f, 1.0f}};  // (40, 40) already matched directly
  const auto proposals = ProposeThroughTracks(pairs, matches);
  ASSERT_EQ(proposals.size(), 3u);
  ASSERT_EQ(proposals[2].size(), 1u);
  EXPECT_FLOAT_EQ(proposals[2][0].x1, 10.5f);
  EXPECT_FLOAT_EQ(proposals[2][0].x2, 30.5f);
  EXPECT_FLOAT_EQ(proposals[2][0].score, 0.9f * 0.5f);
  // (2, 1) through 0: image 2's (30, 30) -> 0's (10, 10) -> 1's (20, 20) is
  // already matched; (60, 60) -> (40, 40) -> (50, 50) too.
  EXPECT_TRUE(proposals[1].empty());
  // (0, 1) through 2: both of image 0's points already matched.
  EXPECT_TRUE(proposals[0].empty());
}

}  // namespace
}  // namespace rgm
