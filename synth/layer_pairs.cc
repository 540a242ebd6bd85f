#include "synth/layer_pairs.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "synth/random.h"
#include <vector>

namespace rgm {
namespace {

double LogUniform(std::mt19937& rng, double max_factor) {
  return std::exp(Uniform(rng, -std::log(max_factor), std::log(max_factor)));
}

struct Layer {
  cv::Mat texture;       // CV_8UC3
  cv::Mat alpha;         // CV_8U, 255 inside the object; empty for the background
  cv::Matx33d to_frame[2];
};

// Similarity about `centre`: rotation, scale, then translation.
cv::Matx33d SimilarityAbout(cv::Point2d centre, double angle, double scale, cv::Point2d shift) {
  const double c = scale * std::cos(angle), s = scale * std::sin(angle);
  return {c, -s, centre.x + shift.x - (c * centre.x - s * centre.y),
          s, c,  centre.y + shift.y - (s * centre.x + c * centre.y),
          0, 0,  1};
}

// A crop of `size` from a random photo at a random scale (never enlarged by
// more than 2x, shrunk by pyramids so that it does not alias).
cv::Mat RandomCrop(const PhotoBank& bank, std::mt19937& rng, cv::Size size) {
  const cv::Mat& photo = bank.Random(rng);
  const double fit = std::min(photo.cols / double(size.width), photo.rows / double(size.height));
  const double scale = std::exp(Uniform(rng, std::log(std::min(0.5, fit)), std::log(std::max(fit, 0.51))));
  cv::Mat source = photo;
  double s = scale;
  while (s > 2.0 && source.cols / 2 >= size.width && source.rows / 2 >= size.height) {
    cv::pyrDown(source, source);
    s /= 2.0;
  }
  const double w = size.width * s, h = size.height * s;
  const double x0 = Uniform(rng, 0, std::max(0.0, source.cols - w)), y0 = Uniform(rng, 0, std::max(0.0, source.rows - h));
  const cv::Matx23d crop(s, 0, x0, 0, s, y0);  // output -> source
  cv::Mat out;
  cv::warpAffine(source, out, crop, size, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
  return out;
}

// A star-shaped polygon or an ellipse filling most of a side x side canvas.
cv::Mat RandomShape(std::mt19937& rng, int side) {
  cv::Mat alpha(side, side, CV_8U, cv::Scalar(0));
  const cv::Point2d c(side / 2.0, side / 2.0);
  if (Uniform(rng, 0, 1) < 0.35) {
    const cv::Size axes(int(side * Uniform(rng, 0.25, 0.48)), int(side * Uniform(rng, 0.25, 0.48)));
    cv::ellipse(alpha, cv::Point(side / 2, side / 2), axes, Uniform(rng, 0, 180), 0, 360, cv::Scalar(255), cv::FILLED,
                cv::LINE_8);
  } else {
    const int n = 5 + static_cast<int>(rng() % 9);
    std::vector<cv::Point> poly;
    for (int i = 0; i < n; ++i) {
      const double a = 2 * M_PI * (i + Uniform(rng, -0.3, 0.3)) / n;
      const double r = side * Uniform(rng, 0.18, 0.48);
      poly.emplace_back(int(c.x + r * std::cos(a)), int(c.y + r * std::sin(a)));
    }
    cv::fillPoly(alpha, std::vector<std::vector<cv::Point>>{poly}, cv::Scalar(255), cv::LINE_8);
  }
  return alpha;
}

}  // namespace

template <>
FlowSample LayerPairGenerator::Sample(std::mt19937& rng) const {
  const LayerPairOptions& o = options_;
  const int w = o.width, h = o.height;
  const cv::Point2d centre(w / 2.0, h / 2.0);
  std::vector<Layer> layers;

  // Background: a crop with a margin, so that both frames stay inside it.
  {
    Layer bg;
    const int margin = static_cast<int>(0.35 * std::max(w, h));
    bg.texture = RandomCrop(*bank_, rng, cv::Size(w + 2 * margin, h + 2 * margin));
    const cv::Matx33d place(1, 0, -margin, 0, 1, -margin, 0, 0, 1);
    const double d = o.background_perspective;
    std::vector<cv::Point2f> src = {{0, 0}, {float(w), 0}, {float(w), float(h)}, {0, float(h)}}, dst;
    const cv::Matx33d motion =
        SimilarityAbout(centre, Uniform(rng, -1, 1) * o.background_rotation_deg * M_PI / 180,
                        LogUniform(rng, o.background_scale),
                        {Uniform(rng, -1, 1) * o.background_translation * w, Uniform(rng, -1, 1) * o.background_translation * h});
    for (const auto& p : src) {
      const cv::Point2d q = ApplyHomography(motion, p.x, p.y);
      dst.emplace_back(float(q.x + Uniform(rng, -d, d) * w), float(q.y + Uniform(rng, -d, d) * h));
    }
    const cv::Matx33d H(cv::getPerspectiveTransform(src, dst));
    const bool reverse = rng() % 2;  // which frame gets the identity placement
    bg.to_frame[reverse ? 1 : 0] = place;
    bg.to_frame[reverse ? 0 : 1] = H * place;
    layers.push_back(bg);
  }
  // Objects, back to front.
  const int count = o.min_objects + static_cast<int>(rng() % (o.max_objects - o.min_objects + 1));
  const double base = std::min(w, h);
  for (int i = 0; i < count; ++i) {
    Layer obj;
    const int side = std::max(8, static_cast<int>(base * Uniform(rng, o.min_object_size, o.max_object_size)));
    obj.texture = RandomCrop(*bank_, rng, cv::Size(side, side));
    obj.alpha = RandomShape(rng, side);
    const cv::Point2d at(Uniform(rng, -0.1, 1.1) * w, Uniform(rng, -0.1, 1.1) * h);
    const cv::Point2d half(side / 2.0, side / 2.0);
    const cv::Matx33d place = SimilarityAbout(half, Uniform(rng, -M_PI, M_PI), 1.0, at - half);
    const cv::Matx33d motion =
        SimilarityAbout(at, Uniform(rng, -1, 1) * o.object_rotation_deg * M_PI / 180, LogUniform(rng, o.object_scale),
                        {Uniform(rng, -1, 1) * o.object_translation * w, Uniform(rng, -1, 1) * o.object_translation * h});
    obj.to_frame[0] = place;
    obj.to_frame[1] = motion * place;
    layers.push_back(obj);
  }

  // Render both frames, front-most layer index per pixel.
  cv::Mat image[2], front[2];
  for (int f = 0; f < 2; ++f) {
    image[f] = cv::Mat(h, w, CV_8UC3, cv::Scalar::all(0));
    front[f] = cv::Mat(h, w, CV_8U, cv::Scalar(0));
    for (size_t l = 0; l < layers.size(); ++l) {
      const Layer& L = layers[l];
      const cv::Mat M = cv::Mat(L.to_frame[f]);
      cv::Mat colour;
      cv::warpPerspective(L.texture, colour, M, image[f].size(), cv::INTER_LINEAR,
                          L.alpha.empty() ? cv::BORDER_REFLECT : cv::BORDER_CONSTANT);
      if (L.alpha.empty()) {
        colour.copyTo(image[f]);
        continue;
      }
      cv::Mat a;
      cv::warpPerspective(L.alpha, a, M, image[f].size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
      // Blend by the interpolated alpha (soft borders), own the pixel above one half.
      for (int y = 0; y < h; ++y) {
        const uint8_t* ar = a.ptr<uint8_t>(y);
        const cv::Vec3b* cr = colour.ptr<cv::Vec3b>(y);
        cv::Vec3b* ir = image[f].ptr<cv::Vec3b>(y);
        uint8_t* fr = front[f].ptr<uint8_t>(y);
        for (int x = 0; x < w; ++x) {
          if (!ar[x]) continue;
          const float t = ar[x] / 255.f;
          for (int c = 0; c < 3; ++c) ir[x][c] = cv::saturate_cast<uint8_t>(t * cr[x][c] + (1 - t) * ir[x][c]);
          if (ar[x] >= 128) fr[x] = static_cast<uint8_t>(l);
        }
      }
    }
  }

  FlowSample s;
  s.image0 = image[0];
  s.image1 = image[1];
  s.flow.create(h, w, CV_32FC2);
  s.valid = cv::Mat::ones(h, w, CV_8U);  // every reference pixel's flow is known, hidden or not
  s.visible.create(h, w, CV_8U);
  std::vector<cv::Matx33d> ref_to_tgt(layers.size());
  for (size_t l = 0; l < layers.size(); ++l) ref_to_tgt[l] = layers[l].to_frame[1] * layers[l].to_frame[0].inv();
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const int l = front[0].at<uint8_t>(y, x);
      const cv::Point2d q = ApplyHomography(ref_to_tgt[l], x, y);
      s.flow.at<cv::Vec2f>(y, x) = cv::Vec2f(float(q.x - x), float(q.y - y));
      const int qx = static_cast<int>(std::lround(q.x)), qy = static_cast<int>(std::lround(q.y));
      const bool inside = q.x >= 0 && q.y >= 0 && q.x <= w - 1 && q.y <= h - 1;
      s.visible.at<uint8_t>(y, x) = inside && front[1].at<uint8_t>(qy, qx) == l ? 1 : 0;
    }
  }
  return s;
}

}  // namespace rgm
