#include "matcher/alignment.h"

#include <gtest/gtest.h>

#include <atomic>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "matcher/anchors.h"
#include "matcher/refinement.h"
#include "util/logging.h"

namespace rgm {
namespace {

cv::Point2d Apply(const cv::Matx33d& h, const cv::Point2d& p) {
  const cv::Vec3d v = h * cv::Vec3d(p.x, p.y, 1.0);
  return {v[0] / v[2], v[1] / v[2]};
}

// B shows A's content about `centre`, magnified `zoom` times and turned by
// `degrees`: the homography B -> A (network pixels).
cv::Matx33d ZoomAndTurn(const cv::Size& a, const cv::Size& b, double zoom, double degrees) {
  const double r = degrees * M_PI / 180, c = std::cos(r) / zoom, s = std::sin(r) / zoom;
  const cv::Point2d ca(a.width / 2.0 - 0.5, a.height / 2.0 - 0.5), cb(b.width / 2.0 - 0.5, b.height / 2.0 - 0.5);
  return {c, -s, ca.x - c * cb.x + s * cb.y, s, c, ca.y - s * cb.x - c * cb.y, 0, 0, 1};
}

// A photograph-like test image: random discs and boxes of many sizes and
// colours on a smooth background (features at every scale, nothing periodic).
cv::Mat Collage(const cv::Size& size, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  cv::Mat image(size, CV_8UC3, cv::Scalar(90, 120, 150));
  for (int k = 0; k < 600; ++k) {
    const cv::Point centre(static_cast<int>(u(rng) * size.width), static_cast<int>(u(rng) * size.height));
    const int radius = static_cast<int>(3 + 40 * std::pow(u(rng), 3));
    const cv::Scalar colour(255 * u(rng), 255 * u(rng), 255 * u(rng));
    if (k % 2) {
      cv::circle(image, centre, radius, colour, cv::FILLED, cv::LINE_AA);
    } else {
      cv::rectangle(image, centre - cv::Point(radius, radius / 2), centre + cv::Point(radius, radius), colour,
                    cv::FILLED, cv::LINE_AA);
    }
  }
  cv::GaussianBlur(image, image, cv::Size(3, 3), 0.8);
  return image;
}

// A matcher that knows nothing but "the two images coincide": zero flow,
// full certainty. Right exactly when the pair was aligned by the truth.
class CoincidentMatcher : public DenseMatcherInterface {
 public:
  DenseMatch Match(const ImageView& a, const ImageView& b) override {
    ++calls;
    EXPECT_EQ(a.pixels.size(), b.pixels.size());
    EXPECT_LE(std::max(a.pixels.cols, a.pixels.rows), 320);
    DenseMatch m;
    m.size_a = a.pixels.size();
    m.size_b = b.pixels.size();
    m.flow_ab = cv::Mat(a.pixels.size(), CV_32FC2, cv::Scalar(0, 0));
    m.flow_ba = cv::Mat(b.pixels.size(), CV_32FC2, cv::Scalar(0, 0));
    m.certainty_ab = cv::Mat(a.pixels.size(), CV_32F, cv::Scalar(1));
    m.certainty_ba = cv::Mat(b.pixels.size(), CV_32F, cv::Scalar(1));
    return m;
  }
  std::string Describe() const override { return "coincident"; }
  std::string Fingerprint() const override { return Describe(); }
  void SetFullResolution(bool) override {}
  // Stand-ins for the network's 1/8 features (the coarse search's input):
  // each 8 px cell of the image at the working size described by its blurred
  // grey patch, 4x4 samples 4 px apart, less their mean.
  bool HasLocalFeatures() const override { return true; }
  cv::Mat LocalFeatures(const ImageView& image) override {
    cv::Mat grey;
    cv::cvtColor(image.pixels, grey, cv::COLOR_BGR2GRAY);
    const double s = 320.0 / std::max(grey.cols, grey.rows);
    cv::resize(grey, grey, cv::Size(static_cast<int>(std::lround(grey.cols * s)), static_cast<int>(std::lround(grey.rows * s))),
               0, 0, cv::INTER_AREA);
    grey.convertTo(grey, CV_32F);
    cv::GaussianBlur(grey, grey, cv::Size(0, 0), 2.0);
    const int w = grey.cols / 8, h = grey.rows / 8;
    cv::Mat out(w * h, 16, CV_32F);
    for (int i = 0; i < h; ++i) {
      for (int j = 0; j < w; ++j) {
        float* row = out.ptr<float>(i * w + j);
        float mean = 0;
        for (int k = 0; k < 16; ++k) {
          const int x = std::clamp(8 * j + 4 + 4 * (k % 4) - 6, 0, grey.cols - 1);
          const int y = std::clamp(8 * i + 4 + 4 * (k / 4) - 6, 0, grey.rows - 1);
          mean += row[k] = grey.at<float>(y, x);
        }
        for (int k = 0; k < 16; ++k) row[k] -= mean / 16;
      }
    }
    return out;
  }
  double CertaintyThreshold() const override { return 0.5; }
  int WorkingMaxSide() const override { return 320; }
  bool MatchesAnyImage() const override { return true; }
  std::string PrecisionName() const override { return ""; }
  bool AdoptPrecision(const std::string&) override { return false; }
  int calls = 0;
};

// A 640x480 collage and its view zoomed `zoom` times about the centre and
// turned by `degrees`, each prepared for refinement with its anchors.
struct WarpedPair {
  WarpedPair(double zoom, double degrees, uint32_t seed) {
    a_from_b = ZoomAndTurn(kSize, kSize, zoom, degrees);
    image_a = Collage(kSize, seed);
    cv::warpPerspective(image_a, image_b, cv::Mat(a_from_b), kSize, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
    anchors.min_certainty = 0.5;
    ga = RefinementImage(image_a, refinement.levels);
    gb = RefinementImage(image_b, refinement.levels);
    aa = DetectAnchors(ga, anchors);
    ab = DetectAnchors(gb, anchors);
  }
  AlignedPairResult Align(DenseMatcherInterface& matcher, PairAligner& aligner,
                          const std::vector<Correspondence>& matches = {}) const {
    return AlignWeakPair(matcher, aligner, {"a", image_a}, {"b", image_b}, matches, aa, ab, ga, gb, anchors, refinement);
  }
  // Matches whose end in B lands, through the truth, within `tolerance` px of their end in A.
  int Within(const std::vector<Correspondence>& matches, double tolerance) const {
    int n = 0;
    for (const Correspondence& c : matches) {
      const cv::Point2d t = Apply(a_from_b, {FromColmapPixel(c.x2), FromColmapPixel(c.y2)});
      n += cv::norm(t - cv::Point2d(FromColmapPixel(c.x1), FromColmapPixel(c.y1))) < tolerance ? 1 : 0;
    }
    return n;
  }
  static inline const cv::Size kSize{640, 480};
  cv::Matx33d a_from_b;
  cv::Mat image_a, image_b;
  RefinementOptions refinement;
  AnchorOptions anchors;
  RefinementImage ga, gb;
  AnchorPoints aa, ab;
};

TEST(Alignment, TheCanvasIsTheFrameOfTheZoomedInImageCroppedToTheOverlap) {
  const cv::Size a(640, 480), b(600, 400);
  // B zoomed in 3x: its content is larger, so the canvas is B's frame and A is magnified into it.
  const AlignedCanvas in = MakeAlignedCanvas(a, b, ZoomAndTurn(a, b, 3.0, 40), 320);
  EXPECT_FALSE(in.frame_a);
  EXPECT_EQ(std::max(in.size.width, in.size.height), 320);
  EXPECT_NEAR(in.canvas_from_b(0, 0), 320.0 / 600, 1e-9);  // B only scaled to the canvas, no turn
  EXPECT_NEAR(in.canvas_from_b(0, 1), 0.0, 1e-12);
  EXPECT_NEAR(in.size.height, 400 * 320.0 / 600, 1.0);  // all of B lies inside A: nothing cropped
  // B zoomed out 3x: A's frame, cropped to where B still sees it (all of A), B magnified.
  const AlignedCanvas out = MakeAlignedCanvas(a, b, ZoomAndTurn(a, b, 1 / 3.0, -120), 320);
  EXPECT_TRUE(out.frame_a);
  EXPECT_NEAR(out.size.height, 480 * 320.0 / 640, 1.0);
  // A small overlap: B shifted so that only A's left part is seen; the canvas is cropped to it.
  cv::Matx33d shifted = ZoomAndTurn(a, b, 1 / 2.0, 0);
  shifted(0, 2) -= 700;  // B's right half covers the left ~third of A
  const AlignedCanvas crop = MakeAlignedCanvas(a, b, shifted, 320);
  EXPECT_TRUE(crop.frame_a);
  const cv::Point2d left = Apply(crop.canvas_from_a, {-0.5, 240}), right = Apply(crop.canvas_from_a, {639.5, 240});
  EXPECT_NEAR(left.x, -0.5, 1e-6);
  EXPECT_EQ(crop.size.height, 320);  // the strip is taller than wide
  EXPECT_LT(crop.size.width, 0.6 * crop.size.height);
  EXPECT_GT(right.x, 2.0 * crop.size.width);  // A's right edge lies far off the canvas
}

TEST(Alignment, FlowsOfAnAlignedMatchAreComposedBackToTheOriginalPixels) {
  const cv::Size a(640, 480), b(512, 384);
  const cv::Matx33d a_from_b = ZoomAndTurn(a, b, 2.5, 75);
  const cv::Mat image_a = Collage(a, 1), image_b = Collage(b, 2);
  CoincidentMatcher matcher;
  PairAligner aligner(AlignmentOptions{});
  AlignmentHypothesis truth;
  truth.a_from_b = a_from_b;
  const DenseMatch m = aligner.MatchAligned(matcher, {"a", image_a}, {"b", image_b}, truth);
  EXPECT_EQ(matcher.calls, 1);
  ASSERT_FALSE(m.flow_ab.empty());  // the matcher gave full maps, so the composed ones are full too
  EXPECT_EQ(m.flow_ab.size(), a);
  EXPECT_EQ(m.flow_ba.size(), b);
  const FlowField ab = m.ab(), ba = m.ba();
  int inside = 0;
  for (double y = 10; y < b.height; y += 37) {
    for (double x = 10; x < b.width; x += 41) {
      const cv::Point2d p = Apply(a_from_b, {x, y});  // where B's (x, y) is seen in A
      const cv::Vec2f f = ba.Flow(static_cast<float>(x), static_cast<float>(y));
      EXPECT_NEAR(x + f[0], p.x, 1e-2);
      EXPECT_NEAR(y + f[1], p.y, 1e-2);
      EXPECT_GT(ba.Certainty(static_cast<float>(x), static_cast<float>(y)), 0.5f);
      const int px = static_cast<int>(std::lround(p.x)), py = static_cast<int>(std::lround(p.y));
      if (px < 1 || py < 1 || px > a.width - 2 || py > a.height - 2) continue;
      const cv::Vec2f g = ab.Flow(static_cast<float>(px), static_cast<float>(py));
      const cv::Point2d q = Apply(a_from_b.inv(), {static_cast<double>(px), static_cast<double>(py)});
      EXPECT_NEAR(px + g[0], q.x, 1e-2);
      EXPECT_NEAR(py + g[1], q.y, 1e-2);
      // The full-resolution map holds the same values.
      const cv::Vec2f h = m.flow_ab.at<cv::Vec2f>(py, px);
      EXPECT_NEAR(h[0], g[0], 1e-3);
      ++inside;
    }
  }
  EXPECT_GT(inside, 40);
  // A's corners are outside B's view (B is zoomed in): off the canvas, no certainty.
  EXPECT_EQ(ab.Certainty(2, 2), 0.0f);
  EXPECT_EQ(m.certainty_ab.at<float>(a.height - 3, a.width - 3), 0.0f);
}

TEST(Alignment, FeatureHypothesisRecoversAStrongZoomAndTurn) {
  const cv::Size a(640, 480), b(640, 480);
  const cv::Matx33d a_from_b = ZoomAndTurn(a, b, 2.8, 135);
  const cv::Mat image_a = Collage(a, 3);
  cv::Mat image_b;
  cv::warpPerspective(image_a, image_b, cv::Mat(a_from_b), b, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  PairAligner aligner(AlignmentOptions{});
  const auto hypotheses = aligner.Hypotheses({"a", image_a}, {"b", image_b}, {});
  ASSERT_EQ(hypotheses.size(), 1u);
  EXPECT_EQ(hypotheses[0].source, "sift");
  EXPECT_GE(hypotheses[0].inliers, 50);
  for (const cv::Point2d c : {cv::Point2d(0, 0), cv::Point2d(639, 0), cv::Point2d(639, 479), cv::Point2d(0, 479)}) {
    const cv::Point2d t = Apply(a_from_b, c), e = Apply(hypotheses[0].a_from_b, c);
    EXPECT_LT(cv::norm(t - e), 2.0) << c;
  }
  // Scale and turn as the network saw the pair: B's pixels are 2.8x smaller in A.
  EXPECT_NEAR(1.0 / hypotheses[0].scale, 2.8, 0.1);
  EXPECT_NEAR(std::abs(hypotheses[0].rotation_deg), 135.0, 2.0);
  // Unrelated images give no hypothesis (nothing is matched then).
  EXPECT_TRUE(aligner.Hypotheses({"a", image_a}, {"c", Collage(b, 4)}, {}).empty());
  // Nor does a pair inside the network's range (1.2x, 10 deg): the first pass saw it so.
  cv::Mat near_b;
  cv::warpPerspective(image_a, near_b, cv::Mat(ZoomAndTurn(a, b, 1.2, 10)), b, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  EXPECT_TRUE(aligner.Hypotheses({"a", image_a}, {"near", near_b}, {}).empty());
  AlignmentOptions every;
  every.min_scale_change = 1;
  every.min_rotation_deg = 0;
  EXPECT_EQ(PairAligner(every).Hypotheses({"a", image_a}, {"near", near_b}, {}).size(), 1u);
}

TEST(Alignment, FeaturesPreparedAheadAreThoseOfEachPair) {
  const cv::Size size(640, 480);
  const cv::Matx33d a_from_b = ZoomAndTurn(size, size, 2.8, 135);
  const cv::Mat image_a = Collage(size, 3);
  cv::Mat image_b;
  cv::warpPerspective(image_a, image_b, cv::Mat(a_from_b), size, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  const cv::Mat image_c = Collage(size, 4);
  PairAligner serial(AlignmentOptions{});
  const FeaturePairs expected = serial.FeaturePairsOf({"a", image_a}, {"b", image_b});
  ASSERT_GE(expected.size(), 50u);

  PairAligner ahead(AlignmentOptions{});
  std::atomic<int> reads{0};
  const auto source = [&](const std::string& name, const cv::Mat& pixels) {
    return PairAligner::FeatureSource{name, pixels.size(), [&reads, pixels] {
                                        ++reads;
                                        return pixels;
                                      },
                                      nullptr};
  };
  ahead.PrepareFeatures({source("a", image_a), source("b", image_b), source("c", image_c), source("a", image_a)});
  EXPECT_EQ(reads.load(), 3);  // each image once
  // Blank pixels under the same names and sizes: the pairs find the prepared features, not these.
  const cv::Mat blank(size, CV_8UC3, cv::Scalar(128, 128, 128));
  const FeaturePairs found = ahead.FeaturePairsOf({"a", blank}, {"b", blank});
  ASSERT_EQ(found.size(), expected.size());
  for (size_t k = 0; k < found.size(); ++k) {
    EXPECT_EQ(found.a[k], expected.a[k]);
    EXPECT_EQ(found.b[k], expected.b[k]);
    EXPECT_EQ(found.angle_b[k], expected.angle_b[k]);
  }
  ahead.PrepareFeatures({source("a", image_a)});
  EXPECT_EQ(reads.load(), 3);  // kept: not read again
  // An image that cannot be read then is left to the pair that needs it, which reads it.
  ahead.PrepareFeatures({PairAligner::FeatureSource{"d", size, []() -> cv::Mat { throw UserError("d: unreadable"); },
                                                    nullptr}});
  EXPECT_EQ(ahead.FeaturePairsOf({"a", blank}, {"d", image_b}).size(), expected.size());
}

TEST(Alignment, AForeshortenedPairIsJudgedWhereItsMatchesAre) {
  // B sees A's plane obliquely: B -> A is (x, y) / w with w = 1 - x / 1280, so
  // B's pixels grow 1.5 / w^1.5 times in A. The part of B inside A (x < 427)
  // has its corners' mean at x ~ 200 (1.3x: within the network's range), but
  // the pair's matches lie at x 340-420 (1.6-1.8x: beyond it), where a
  // courtyard's oblique view shows the wall both images see.
  const cv::Size a(640, 480), b(640, 480);
  const cv::Matx33d a_from_b(1, 0, 0, 0, 1, 0, -1.0 / 1280, 0, 1);
  std::vector<Correspondence> matches;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> ux(340, 420), uy(100, 300);
  for (int k = 0; k < 200; ++k) {
    const cv::Point2d pb(ux(rng), uy(rng)), pa = Apply(a_from_b, pb);
    matches.push_back({ToColmapPixel(static_cast<float>(pa.x)), ToColmapPixel(static_cast<float>(pa.y)),
                       ToColmapPixel(static_cast<float>(pb.x)), ToColmapPixel(static_cast<float>(pb.y)), 1.f});
  }
  AlignmentOptions from_matches;
  from_matches.features = AlignmentFeatures::kNone;
  const cv::Mat image(a, CV_8UC3, cv::Scalar(128, 128, 128));
  const auto hypotheses = PairAligner(from_matches).Hypotheses({"a", image}, {"b", image}, matches);
  ASSERT_EQ(hypotheses.size(), 1u);
  EXPECT_EQ(hypotheses[0].inliers, 200);
  EXPECT_NEAR(hypotheses[0].centre_b.x, 380, 10);
  EXPECT_GT(hypotheses[0].scale, 1.55);
  EXPECT_LT(hypotheses[0].scale, 1.85);
}

TEST(Alignment, AWeakPairIsAlignedMatchedAgainAndRefinedAtFullResolution) {
  // B: A's centre zoomed 2.2x and turned 120 degrees, beyond what the network holds. The first pass
  // found nothing; the feature hypothesis aligns the pair, the (coincident) matcher matches the
  // canvas, and the composed flow, looked up at the anchors and refined, gives exact matches.
  const WarpedPair pair(2.2, 120, 6);
  CoincidentMatcher matcher;
  PairAligner aligner(AlignmentOptions{});
  const AlignedPairResult r = pair.Align(matcher, aligner);
  EXPECT_TRUE(r.weak);
  EXPECT_EQ(r.first_support, 0);
  EXPECT_EQ(r.aligned_by, "sift");
  EXPECT_EQ(matcher.calls, 1);
  // Of A's ~1650 anchors ~350 lie in B's view, and B's are 2.2x apart in A:
  // ~130 snap both ways.
  ASSERT_GE(r.matches.size(), 100u);
  EXPECT_GE(r.support, static_cast<int>(0.95 * r.matches.size()));
  EXPECT_GE(pair.Within(r.matches, 1.5), static_cast<int>(0.9 * r.matches.size()));
  // A pair with enough support keeps its matches and pays nothing.
  const AlignedPairResult strong = pair.Align(matcher, aligner, r.matches);
  EXPECT_FALSE(strong.weak);
  EXPECT_EQ(matcher.calls, 1);
  EXPECT_EQ(strong.matches.size(), r.matches.size());
}

TEST(Alignment, AWeakPairNoHomographyAlignsIsSeededByItsFeatureMatches) {
  // B: A zoomed 1.8x and turned 70 degrees. No hypothesis may be matched (min_inliers out of reach,
  // as for a viewpoint change on a non-planar scene), so the network is never called: the feature
  // matches consistent with one fundamental matrix predict, through each keypoint's scale and angle,
  // where the anchors around it land; refined and snapped, they are exact.
  const WarpedPair pair(1.8, 70, 8);
  CoincidentMatcher matcher;
  AlignmentOptions options;
  options.from_matches = false;
  options.min_inliers = 1000000;
  PairAligner aligner(options);
  const AlignedPairResult r = pair.Align(matcher, aligner);
  EXPECT_TRUE(r.weak);
  EXPECT_EQ(matcher.calls, 0);
  EXPECT_EQ(r.aligned_by, "seeds");
  EXPECT_GE(r.seeds, 20);
  ASSERT_GE(r.matches.size(), 100u);
  EXPECT_EQ(static_cast<int>(r.matches.size()), r.seeded);
  // As for the aligned pair: an anchor of B and its nearest in A are separately detected corners,
  // up to the snap radius apart (shrunk by the zoom, ~1.7 px).
  EXPECT_GE(pair.Within(r.matches, 1.5), static_cast<int>(0.9 * r.matches.size()));
  EXPECT_EQ(pair.Within(r.matches, 3.0), static_cast<int>(r.matches.size()));
  // Two unrelated images: too few consistent feature matches to seed anything.
  const cv::Mat other = Collage(WarpedPair::kSize, 9);
  const RefinementImage go(other, pair.refinement.levels);
  const AnchorPoints ao = DetectAnchors(go, pair.anchors);
  const AlignedPairResult none = AlignWeakPair(matcher, aligner, {"a", pair.image_a}, {"o", other}, {}, pair.aa, ao,
                                               pair.ga, go, pair.anchors, pair.refinement);
  EXPECT_TRUE(none.weak);
  EXPECT_EQ(none.seeds, 0);
  EXPECT_TRUE(none.matches.empty());
  EXPECT_EQ(none.aligned_by, "");
}

TEST(Alignment, TheCoarseSearchFindsATurnAndZoomNoOtherHypothesisGives) {
  // B: A's centre zoomed 2.5x and turned 135 degrees, with neither the first pass's matches nor
  // features to make a hypothesis. The search over turns and scales on the matcher's 1/8 features
  // (here patch descriptors) finds the similarity; the canvas it renders is matched and exact.
  const WarpedPair pair(2.5, 135, 11);
  CoincidentMatcher matcher;
  AlignmentOptions options;
  options.from_matches = false;
  options.features = AlignmentFeatures::kNone;
  options.search = true;
  PairAligner aligner(options);
  const AlignmentHypothesis h = aligner.SearchHypothesis(matcher, {"a", pair.image_a}, {"b", pair.image_b});
  EXPECT_EQ(h.source, "search");
  EXPECT_GE(h.inliers, options.search_min_inliers);
  // Within a cell of the search's coarsest map in A (A at 320 px, reduced 2x or 2.8x: 16-23 px).
  for (const cv::Point2d c : {cv::Point2d(0, 0), cv::Point2d(639, 0), cv::Point2d(639, 479), cv::Point2d(0, 479)}) {
    EXPECT_LT(cv::norm(Apply(pair.a_from_b, c) - Apply(h.a_from_b, c)), 20.0) << c;
  }
  const AlignedPairResult r = pair.Align(matcher, aligner);
  EXPECT_TRUE(r.weak);
  EXPECT_TRUE(r.searched);
  EXPECT_EQ(r.aligned_by, "search");
  EXPECT_EQ(matcher.calls, 1);
  ASSERT_GE(r.matches.size(), 100u);
  EXPECT_GE(pair.Within(r.matches, 1.5), static_cast<int>(0.9 * r.matches.size()));
  // Unrelated images: no similarity gathers enough cells, nothing is matched.
  const cv::Mat other = Collage(WarpedPair::kSize, 12);
  EXPECT_EQ(aligner.SearchHypothesis(matcher, {"a", pair.image_a}, {"o", other}).inliers, 0);
  // A pair whose matches have the support asked for pays nothing.
  AlignmentOptions enough = options;
  enough.min_support = r.support;
  PairAligner satisfied(enough);
  const AlignedPairResult strong = pair.Align(matcher, satisfied, r.matches);
  EXPECT_FALSE(strong.searched);
  EXPECT_EQ(matcher.calls, 1);
}

TEST(Alignment, SeedsPredictThroughTheirSimilarityAtAnySize) {
  // One seed: B's keypoint 1.5x A's size and turned 30 degrees. Within its disc the predicted flow is
  // the similarity's; far from it there is nothing. A 4096 px pair keeps its maps reduced (working
  // maps of at most 2048 px) and must predict the same.
  FeaturePairs seed;
  seed.a = {{1000.0f, 800.0f}};
  seed.b = {{1200.0f, 700.0f}};
  seed.size_a = {10.0f};
  seed.size_b = {15.0f};
  seed.angle_a = {100.0f};
  seed.angle_b = {130.0f};
  const double c = 1.5 * std::cos(M_PI / 6), s = 1.5 * std::sin(M_PI / 6);
  for (const cv::Size size : {cv::Size(1600, 1200), cv::Size(4096, 3072)}) {
    const DenseMatch m = SeededMatch(seed, size, size, 2.5);
    EXPECT_EQ(m.flow_ab.empty(), size.width > 2048);
    const FlowField ab = m.ab(), ba = m.ba();
    for (const cv::Point2f d : {cv::Point2f(0, 0), cv::Point2f(10, -5), cv::Point2f(-12, 8)}) {
      const cv::Point2f p = seed.a[0] + d;
      const cv::Vec2f f = ab.Flow(p.x, p.y);
      EXPECT_NEAR(p.x + f[0], 1200 + c * d.x - s * d.y, 0.05) << size;
      EXPECT_NEAR(p.y + f[1], 700 + s * d.x + c * d.y, 0.05) << size;
      EXPECT_EQ(ab.Certainty(p.x, p.y), 1.0f);
    }
    // B -> A: the inverse similarity about B's keypoint.
    const cv::Vec2f g = ba.Flow(1215.0f, 700.0f);
    EXPECT_NEAR(1215.0f + g[0], 1000 + 15 * std::cos(M_PI / 6) / 1.5, 0.05) << size;
    EXPECT_NEAR(700.0f + g[1], 800 - 15 * std::sin(M_PI / 6) / 1.5, 0.05) << size;
    EXPECT_EQ(ab.Certainty(1100.0f, 800.0f), 0.0f);  // 100 px away: beyond the 25 px disc
  }
}

TEST(Alignment, DescriptorsAreMatchedAsMutualNearestNeighboursPassingTheRatioTest) {
  // Rows of unit length: b's rows are a's, shuffled and slightly moved; one row of a has two
  // near-equal neighbours in b (fails the ratio test) and b holds a decoy.
  std::mt19937 rng(3);
  std::normal_distribution<float> g(0, 1);
  const auto unit = [](cv::Mat row) { row /= cv::norm(row); };
  cv::Mat a(50, 16, CV_32F), b(52, 16, CV_32F);
  for (int r = 0; r < a.rows; ++r) {
    for (int c = 0; c < a.cols; ++c) a.at<float>(r, c) = std::abs(g(rng));
    unit(a.row(r));
  }
  std::vector<int> order(a.rows);
  for (int k = 0; k < a.rows; ++k) order[k] = (k * 7 + 3) % a.rows;  // a permutation (7 and 50 coprime)
  for (int k = 0; k < a.rows; ++k) {
    for (int c = 0; c < b.cols; ++c) b.at<float>(order[k], c) = a.at<float>(k, c) + 0.01f * g(rng);
    unit(b.row(order[k]));
  }
  // A second copy of row 0's twin in b: two equally near neighbours, ambiguous.
  b.row(order[0]).copyTo(b.row(50));
  for (int c = 0; c < b.cols; ++c) b.at<float>(50, c) += 0.0001f * g(rng);
  unit(b.row(50));
  for (int c = 0; c < b.cols; ++c) b.at<float>(51, c) = std::abs(g(rng));
  unit(b.row(51));
  for (const bool bfloat16 : {false, true}) {
    const auto m = MatchDescriptors(a, b, 0.8, true, bfloat16);
    EXPECT_EQ(m.size(), 49u) << "bfloat16 " << bfloat16;
    for (const auto& [i, j] : m) {
      EXPECT_NE(i, 0);
      EXPECT_EQ(j, order[i]);
    }
  }
  // Without the mutual check, the decoy's nearest row of a does not matter; with it, a row whose
  // nearest in b prefers another row of a is left out.
  cv::Mat a2 = a.clone();
  b.row(order[5]).copyTo(a2.row(6));  // row 6 of a2 is now b's order[5] itself
  const auto mutual = MatchDescriptors(a2, b, 0.8, true), any = MatchDescriptors(a2, b, 0.8, false);
  const auto has = [](const std::vector<std::pair<int, int>>& m, int i) {
    return std::any_of(m.begin(), m.end(), [&](const auto& p) { return p.first == i; });
  };
  EXPECT_FALSE(has(mutual, 5));
  EXPECT_TRUE(has(any, 5));
  EXPECT_TRUE(has(mutual, 6));
}

TEST(Alignment, GeometricSupportCountsTheMatchesOfOneEpipolarGeometry) {
  // Two cameras looking at random 3-D points; 300 true matches, 200 random ones.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  const cv::Matx33d K(500, 0, 320, 0, 500, 240, 0, 0, 1);
  const double t = 0.3;
  const cv::Matx33d R(std::cos(t), 0, std::sin(t), 0, 1, 0, -std::sin(t), 0, std::cos(t));
  const cv::Vec3d T(-1, 0.1, 0.2);
  std::vector<Correspondence> matches;
  for (int k = 0; k < 300; ++k) {
    const cv::Vec3d X(2 * u(rng), 1.5 * u(rng), 6 + 2 * u(rng));
    const cv::Vec3d x1 = K * X, x2 = K * (R * X + T);
    matches.push_back({static_cast<float>(x1[0] / x1[2]), static_cast<float>(x1[1] / x1[2]),
                       static_cast<float>(x2[0] / x2[2]), static_cast<float>(x2[1] / x2[2]), 1.0f});
  }
  for (int k = 0; k < 200; ++k) {
    matches.push_back({static_cast<float>(320 + 300 * u(rng)), static_cast<float>(240 + 220 * u(rng)),
                       static_cast<float>(320 + 300 * u(rng)), static_cast<float>(240 + 220 * u(rng)), 1.0f});
  }
  const int support = GeometricSupport(matches, 2.0);
  EXPECT_GE(support, 295);
  EXPECT_LE(support, 330);  // a few random matches fall near their epipolar lines by chance
  EXPECT_EQ(GeometricSupport(std::vector<Correspondence>(matches.begin(), matches.begin() + 7), 2.0), 0);
}

}  // namespace
}  // namespace rgm
