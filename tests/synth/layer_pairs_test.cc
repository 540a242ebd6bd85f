#include "synth/layer_pairs.h"

#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace rgm {
namespace {

// Photos of smooth random colour fields: textured enough to check the warp,
// smooth enough that bilinear sampling is exact to a few grey levels.
PhotoBank SmoothBank() {
  std::vector<cv::Mat> photos;
  cv::RNG r(3);
  for (int i = 0; i < 4; ++i) {
    cv::Mat coarse(45, 60, CV_8UC3);
    r.fill(coarse, cv::RNG::UNIFORM, 0, 255);
    cv::Mat photo;
    cv::resize(coarse, photo, cv::Size(800, 600), 0, 0, cv::INTER_CUBIC);
    photos.push_back(photo);
  }
  return PhotoBank(photos);
}

// Mean |I1(p + flow(p)) - I0(p)| over visible pixels away from layer borders.
double WarpError(const FlowSample& s) {
  cv::Mat map(s.flow.size(), CV_32FC2);
  for (int y = 0; y < map.rows; ++y)
    for (int x = 0; x < map.cols; ++x) map.at<cv::Vec2f>(y, x) = s.flow.at<cv::Vec2f>(y, x) + cv::Vec2f(x, y);
  cv::Mat warped;
  cv::remap(s.image1, warped, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  // Away from borders: pixels whose 5x5 neighbourhood moves alike.
  cv::Mat channels[2];
  cv::split(s.flow, channels);
  cv::Mat dx = cv::abs(channels[0] - [&] { cv::Mat b; cv::blur(channels[0], b, cv::Size(5, 5)); return b; }());
  cv::Mat dy = cv::abs(channels[1] - [&] { cv::Mat b; cv::blur(channels[1], b, cv::Size(5, 5)); return b; }());
  cv::Mat valid_eroded;
  cv::erode(s.Visible(), valid_eroded, cv::Mat::ones(5, 5, CV_8U));
  double sum = 0;
  int n = 0;
  for (int y = 0; y < map.rows; ++y)
    for (int x = 0; x < map.cols; ++x) {
      if (!valid_eroded.at<uint8_t>(y, x) || dx.at<float>(y, x) + dy.at<float>(y, x) > 0.2f) continue;
      const cv::Vec3b a = s.image0.at<cv::Vec3b>(y, x), b = warped.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) sum += std::abs(int(a[c]) - int(b[c]));
      n += 3;
    }
  return n ? sum / n : 1e9;
}

TEST(LayerPairs, FlowMapsEveryValidPixelOntoItsColourInTheTarget) {
  const PhotoBank bank = SmoothBank();
  LayerPairGenerator gen(&bank, {});
  std::mt19937 rng(11);
  for (int i = 0; i < 6; ++i) {
    const FlowSample s = gen.Sample(rng);
    ASSERT_EQ(s.image0.size(), cv::Size(320, 256));
    ASSERT_EQ(s.flow.type(), CV_32FC2);
    EXPECT_LT(WarpError(s), 1.0) << "sample " << i;
  }
}

TEST(LayerPairs, ObjectsMoveIndependentlyAndOccludeTheBackground) {
  const PhotoBank bank = SmoothBank();
  LayerPairOptions o;
  o.min_objects = o.max_objects = 5;
  LayerPairGenerator gen(&bank, o);
  std::mt19937 rng(12);
  int occluded_samples = 0;
  for (int i = 0; i < 6; ++i) {
    const FlowSample s = gen.Sample(rng);
    // The flow is known everywhere (dense loss); P marks what stays in view.
    EXPECT_EQ(cv::countNonZero(s.valid), static_cast<int>(s.valid.total())) << "sample " << i;
    const double visible = cv::countNonZero(s.visible) / double(s.visible.total());
    EXPECT_GT(visible, 0.4) << "sample " << i;
    if (visible < 0.995) ++occluded_samples;
    // One homography cannot explain the flow: fit it on all pixels, look at the residual.
    std::vector<cv::Point2f> p, q;
    for (int y = 0; y < s.flow.rows; y += 4)
      for (int x = 0; x < s.flow.cols; x += 4) {
        p.emplace_back(x, y);
        q.emplace_back(cv::Point2f(x, y) + cv::Point2f(s.flow.at<cv::Vec2f>(y, x)[0], s.flow.at<cv::Vec2f>(y, x)[1]));
      }
    const cv::Mat H = cv::findHomography(p, q, 0);
    std::vector<cv::Point2f> hq;
    cv::perspectiveTransform(p, hq, H);
    double worst = 0;
    for (size_t k = 0; k < p.size(); ++k) worst = std::max(worst, double(cv::norm(hq[k] - q[k])));
    EXPECT_GT(worst, 3.0) << "sample " << i << " moves as one plane";
  }
  EXPECT_GE(occluded_samples, 5);
}

TEST(LayerPairs, TheSameSeedGivesTheSamePair) {
  const PhotoBank bank = SmoothBank();
  LayerPairGenerator gen(&bank, {});
  std::mt19937 r1(5), r2(5);
  const FlowSample a = gen.Sample(r1), b = gen.Sample(r2);
  EXPECT_EQ(cv::norm(a.image0, b.image0, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.flow, b.flow, cv::NORM_INF), 0);
}

}  // namespace
}  // namespace rgm
