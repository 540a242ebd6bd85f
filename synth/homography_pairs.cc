#include "synth/homography_pairs.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "synth/random.h"

namespace rgm {
namespace {

// Random homography of a w x h image about its centre.
cv::Matx33d RandomHomography(std::mt19937& rng, const HomographyPairOptions& o) {
  const double w = o.width, h = o.height;
  double max_rot = o.max_rotation_deg;
  if (Uniform(rng, 0, 1) < o.large_rotation_prob) max_rot = 90.0;
  const double angle = Uniform(rng, -max_rot, max_rot) * M_PI / 180.0;
  const double scale = std::exp(Uniform(rng, std::log(o.min_scale), std::log(o.max_scale)));
  const cv::Point2f centre(w / 2, h / 2);
  std::vector<cv::Point2f> src = {{0, 0}, {float(w), 0}, {float(w), float(h)}, {0, float(h)}};
  std::vector<cv::Point2f> dst;
  const double tx = Uniform(rng, -o.max_translation, o.max_translation) * w;
  const double ty = Uniform(rng, -o.max_translation, o.max_translation) * h;
  for (const auto& p : src) {
    const double x = p.x - centre.x, y = p.y - centre.y;
    double rx = scale * (std::cos(angle) * x - std::sin(angle) * y);
    double ry = scale * (std::sin(angle) * x + std::cos(angle) * y);
    rx += Uniform(rng, -o.max_perspective, o.max_perspective) * w;
    ry += Uniform(rng, -o.max_perspective, o.max_perspective) * h;
    dst.emplace_back(float(rx + centre.x + tx), float(ry + centre.y + ty));
  }
  cv::Mat H = cv::getPerspectiveTransform(src, dst);
  return cv::Matx33d(H);
}

// Smooth displacement field [h, w] x 2 from a coarse random grid.
cv::Mat SmoothDeformation(std::mt19937& rng, int h, int w, double amplitude) {
  cv::Mat coarse(3 + rng() % 4, 3 + rng() % 4, CV_32FC2);
  std::normal_distribution<float> n(0.f, static_cast<float>(amplitude));
  for (int i = 0; i < coarse.rows; ++i)
    for (int j = 0; j < coarse.cols; ++j) coarse.at<cv::Vec2f>(i, j) = cv::Vec2f(n(rng), n(rng));
  cv::Mat field;
  cv::resize(coarse, field, cv::Size(w, h), 0, 0, cv::INTER_CUBIC);
  return field;
}

}  // namespace

template <>
FlowSample HomographyPairGenerator::Sample(std::mt19937& rng) const {
  const int w = options_.width, h = options_.height;
  const cv::Mat& photo_full = bank_->Random(rng);
  // Crop scale in photo pixels per output pixel: at most what fits with
  // margin, at least 0.5 (mild upsampling).
  const double fit = std::min(photo_full.cols / (1.3 * w), photo_full.rows / (1.3 * h));
  double crop_scale = std::exp(Uniform(rng, std::log(std::min(0.6, fit)), std::log(std::max(fit, 0.61))));
  // Render from a pre-shrunk photo so that remapping does not alias.
  cv::Mat photo = photo_full;
  double shrink = 1.0;
  while (crop_scale / shrink > 2.0 && photo.cols > 2 * w) {
    cv::pyrDown(photo, photo);
    shrink *= 2.0;
  }
  const double s = crop_scale / shrink;
  const double cx = Uniform(rng, 0.35, 0.65) * photo.cols, cy = Uniform(rng, 0.35, 0.65) * photo.rows;
  const double a0 = Uniform(rng, -M_PI, M_PI);
  // H_a: output pixel -> photo pixel (similarity about the crop centre).
  const cv::Matx33d Ha(s * std::cos(a0), -s * std::sin(a0), cx - s * (std::cos(a0) * w / 2 - std::sin(a0) * h / 2),
                       s * std::sin(a0), s * std::cos(a0), cy - s * (std::sin(a0) * w / 2 + std::cos(a0) * h / 2), 0,
                       0, 1);
  HomographyPairOptions ranges = options_;
  if (Uniform(rng, 0, 1) < options_.mild_prob) {
    ranges.max_rotation_deg *= 0.25;
    ranges.large_rotation_prob = 0;
    ranges.min_scale = std::pow(options_.min_scale, 0.25);
    ranges.max_scale = std::pow(options_.max_scale, 0.25);
    ranges.max_perspective *= 0.25;
    ranges.max_translation *= 0.25;
  }
  const cv::Matx33d Hr = RandomHomography(rng, ranges);
  const cv::Matx33d Hr_inv = Hr.inv();
  const cv::Matx33d Hb = Ha * Hr;
  const cv::Mat deform = SmoothDeformation(rng, h, w, options_.max_deformation * std::max(w, h));

  cv::Mat map0(h, w, CV_32FC2), map1(h, w, CV_32FC2);
  FlowSample sample;
  sample.flow.create(h, w, CV_32FC2);
  sample.valid.create(h, w, CV_8U);
  sample.visible.create(h, w, CV_8U);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const cv::Vec2f d = deform.at<cv::Vec2f>(y, x);
      const double px = x + d[0], py = y + d[1];
      const cv::Point2d a = ApplyHomography(Ha, px, py);
      map0.at<cv::Vec2f>(y, x) = cv::Vec2f(float(a.x), float(a.y));
      const cv::Point2d b = ApplyHomography(Hb, x, y);
      map1.at<cv::Vec2f>(y, x) = cv::Vec2f(float(b.x), float(b.y));
      const cv::Point2d q = ApplyHomography(Hr_inv, px, py);
      sample.flow.at<cv::Vec2f>(y, x) = cv::Vec2f(float(q.x - x), float(q.y - y));
      const bool in_target = q.x >= 0 && q.x <= w - 1 && q.y >= 0 && q.y <= h - 1;
      const cv::Point2d qb = ApplyHomography(Hb, q.x, q.y);
      // Known where the reference shows the photo (not its mirrored border),
      // also when it leaves the target; visible where it lands on the photo
      // inside the target.
      const bool ref_in_photo = a.x >= 0 && a.y >= 0 && a.x <= photo.cols - 1 && a.y <= photo.rows - 1;
      const bool tgt_in_photo = qb.x >= 0 && qb.y >= 0 && qb.x <= photo.cols - 1 && qb.y <= photo.rows - 1;
      sample.valid.at<uint8_t>(y, x) = ref_in_photo ? 1 : 0;
      sample.visible.at<uint8_t>(y, x) = in_target && ref_in_photo && tgt_in_photo ? 1 : 0;
    }
  }
  cv::remap(photo, sample.image0, map0, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  cv::remap(photo, sample.image1, map1, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  return sample;
}

}  // namespace rgm
