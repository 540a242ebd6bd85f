#include "train/datasets.h"

#include <opencv2/imgproc.hpp>

#include "synth/random.h"
#include "util/logging.h"

namespace rgm {
namespace {

void JitterColour(cv::Mat& rgb, std::mt19937& rng, const AugmentOptions& o) {
  cv::Mat f;
  rgb.convertTo(f, CV_32FC3, 1.0 / 255.0);
  const double b = Uniform(rng, 1 - o.brightness, 1 + o.brightness);
  const double c = Uniform(rng, 1 - o.contrast, 1 + o.contrast);
  const double s = Uniform(rng, 1 - o.saturation, 1 + o.saturation);
  const double h = Uniform(rng, -o.hue, o.hue);
  f *= b;
  const cv::Scalar mean = cv::mean(f);
  const double grey_mean = 0.299 * mean[0] + 0.587 * mean[1] + 0.114 * mean[2];
  f.convertTo(f, -1, c, grey_mean * (1.0 - c));
  cv::min(cv::max(f, 0.0), 1.0, f);
  cv::Mat hsv;
  cv::cvtColor(f, hsv, cv::COLOR_RGB2HSV);  // H in [0, 360)
  std::vector<cv::Mat> ch;
  cv::split(hsv, ch);
  ch[0] += h * 360.0;
  for (int y = 0; y < ch[0].rows; ++y) {
    float* p = ch[0].ptr<float>(y);
    for (int x = 0; x < ch[0].cols; ++x) p[x] = std::fmod(p[x] + 720.f, 360.f);
  }
  ch[1] *= s;
  cv::min(cv::max(ch[1], 0.0), 1.0, ch[1]);
  cv::merge(ch, hsv);
  cv::cvtColor(hsv, f, cv::COLOR_HSV2RGB);
  if (o.noise_std > 0) {
    cv::Mat noise(f.size(), f.type());
    cv::randn(noise, 0.0, Uniform(rng, 0, o.noise_std));
    f += noise;
  }
  f.convertTo(rgb, CV_8UC3, 255.0);
}
}  // namespace

void MixedSource::Add(std::shared_ptr<FlowSource> source, double weight) {
  RGM_CHECK(weight > 0) << "source weight must be positive";
  sources_.push_back(std::move(source));
  weights_.push_back(weight);
}

FlowSample MixedSource::Sample(std::mt19937& rng) {
  RGM_CHECK(!sources_.empty()) << "no training sources";
  std::discrete_distribution<size_t> pick(weights_.begin(), weights_.end());
  return sources_[pick(rng)]->Sample(rng);
}

std::string MixedSource::Name() const {
  std::string name;
  double total = 0;
  for (double w : weights_) total += w;
  for (size_t i = 0; i < sources_.size(); ++i) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.2f", weights_[i] / total);
    name += (i ? " + " : "") + std::string(buf) + " " + sources_[i]->Name();
  }
  return name;
}

void PhotometricAugment(FlowSample& s, std::mt19937& rng, const AugmentOptions& o) {
  cv::setRNGSeed(static_cast<int>(rng()));
  if (Uniform(rng, 0, 1) < o.asymmetric_prob) {
    JitterColour(s.image0, rng, o);
    JitterColour(s.image1, rng, o);
  } else {
    // The same jitter on both: jitter the two side by side.
    cv::Mat both;
    cv::hconcat(s.image0, s.image1, both);
    JitterColour(both, rng, o);
    both(cv::Rect(0, 0, s.image0.cols, s.image0.rows)).copyTo(s.image0);
    both(cv::Rect(s.image0.cols, 0, s.image1.cols, s.image1.rows)).copyTo(s.image1);
  }
  if (Uniform(rng, 0, 1) < o.eraser_prob) {
    const cv::Scalar mean = cv::mean(s.image1);
    const int n = 1 + rng() % 2;
    for (int i = 0; i < n; ++i) {
      const int w = 20 + rng() % 60, h = 20 + rng() % 60;
      const int x = rng() % std::max(1, s.image1.cols - w), y = rng() % std::max(1, s.image1.rows - h);
      cv::rectangle(s.image1, cv::Rect(x, y, w, h), mean, cv::FILLED);
    }
  }
}

FlowSample SpatialAugment(const FlowSample& in, std::mt19937& rng, const SpatialAugmentOptions& o) {
  double sx = std::pow(2.0, Uniform(rng, o.min_log2_scale, o.max_log2_scale)), sy = sx;
  if (Uniform(rng, 0, 1) < o.stretch_prob) {
    const double st = std::pow(2.0, Uniform(rng, -o.max_log2_stretch, o.max_log2_stretch));
    sx *= st;
    sy /= st;
  }
  // Never smaller than the crop.
  const double min_s = std::max(double(o.crop_width + 8) / in.image0.cols, double(o.crop_height + 8) / in.image0.rows);
  if (std::min(sx, sy) < min_s) {
    const double f = min_s / std::min(sx, sy);
    sx *= f;
    sy *= f;
  }
  FlowSample out;
  const cv::Size size(static_cast<int>(std::round(in.image0.cols * sx)), static_cast<int>(std::round(in.image0.rows * sy)));
  cv::resize(in.image0, out.image0, size, 0, 0, cv::INTER_LINEAR);
  cv::resize(in.image1, out.image1, size, 0, 0, cv::INTER_LINEAR);
  const double rx = double(size.width) / in.image0.cols, ry = double(size.height) / in.image0.rows;
  if (o.sparse) {
    // Move every valid ground-truth point to its nearest new pixel.
    out.flow = cv::Mat::zeros(size, CV_32FC2);
    out.valid = cv::Mat::zeros(size, CV_8U);
    out.visible = cv::Mat::zeros(size, CV_8U);
    const cv::Mat& in_visible = in.Visible();
    for (int y = 0; y < in.flow.rows; ++y) {
      for (int x = 0; x < in.flow.cols; ++x) {
        if (!in.valid.at<uint8_t>(y, x)) continue;
        const int nx = static_cast<int>(std::round((x + 0.5) * rx - 0.5));
        const int ny = static_cast<int>(std::round((y + 0.5) * ry - 0.5));
        if (nx < 0 || ny < 0 || nx >= size.width || ny >= size.height) continue;
        const cv::Vec2f f = in.flow.at<cv::Vec2f>(y, x);
        out.flow.at<cv::Vec2f>(ny, nx) = cv::Vec2f(float(f[0] * rx), float(f[1] * ry));
        out.valid.at<uint8_t>(ny, nx) = 1;
        out.visible.at<uint8_t>(ny, nx) = in_visible.at<uint8_t>(y, x);
      }
    }
  } else {
    cv::resize(in.flow, out.flow, size, 0, 0, cv::INTER_LINEAR);
    std::vector<cv::Mat> ch;
    cv::split(out.flow, ch);
    ch[0] *= rx;
    ch[1] *= ry;
    cv::merge(ch, out.flow);
    cv::resize(in.valid, out.valid, size, 0, 0, cv::INTER_NEAREST);
    cv::resize(in.Visible(), out.visible, size, 0, 0, cv::INTER_NEAREST);
  }
  if (Uniform(rng, 0, 1) < o.hflip_prob) {
    cv::flip(out.image0, out.image0, 1);
    cv::flip(out.image1, out.image1, 1);
    cv::flip(out.flow, out.flow, 1);
    cv::flip(out.valid, out.valid, 1);
    cv::flip(out.visible, out.visible, 1);
    std::vector<cv::Mat> ch;
    cv::split(out.flow, ch);
    ch[0] *= -1;
    cv::merge(ch, out.flow);
  }
  const int x0 = rng() % (size.width - o.crop_width + 1), y0 = rng() % (size.height - o.crop_height + 1);
  const cv::Rect roi(x0, y0, o.crop_width, o.crop_height);
  // The target keeps its full extent: flows into it stay valid, so the
  // target is cropped at the same place (flow unchanged by a shared shift).
  FlowSample crop;
  crop.image0 = out.image0(roi).clone();
  crop.image1 = out.image1(roi).clone();
  crop.flow = out.flow(roi).clone();
  crop.valid = out.valid(roi).clone();
  crop.visible = out.visible(roi).clone();
  // Flows that leave the cropped target stay known (the loss keeps them, as
  // the dense loss on FlyingChairs does) but are no longer visible.
  for (int y = 0; y < crop.flow.rows; ++y) {
    for (int x = 0; x < crop.flow.cols; ++x) {
      const cv::Vec2f f = crop.flow.at<cv::Vec2f>(y, x);
      const float tx = x + f[0], ty = y + f[1];
      if (tx < 0 || ty < 0 || tx > o.crop_width - 1 || ty > o.crop_height - 1) crop.visible.at<uint8_t>(y, x) = 0;
    }
  }
  return crop;
}

torch::Tensor ImageToTensor(const cv::Mat& rgb) {
  RGM_CHECK(rgb.type() == CV_8UC3) << "ImageToTensor expects CV_8UC3";
  cv::Mat c = rgb.isContinuous() ? rgb : rgb.clone();
  auto t = torch::from_blob(c.data, {c.rows, c.cols, 3}, torch::kUInt8).clone();
  return t.permute({2, 0, 1}).to(torch::kFloat32).div_(255.0);
}

cv::Mat TensorToImage(const torch::Tensor& chw) {
  auto t = (chw.detach().to(torch::kCPU).clamp(0, 1) * 255.0).round().to(torch::kUInt8).permute({1, 2, 0}).contiguous();
  cv::Mat m(t.size(0), t.size(1), CV_8UC3);
  std::memcpy(m.data, t.data_ptr(), t.numel());
  return m;
}

FlowBatch ToBatch(const std::vector<FlowSample>& samples) {
  std::vector<torch::Tensor> i0, i1, fl, va, vi;
  auto mask = [](const cv::Mat& m) {
    cv::Mat c = m.isContinuous() ? m : m.clone();
    return torch::from_blob(c.data, {c.rows, c.cols}, torch::kUInt8).clone().to(torch::kFloat32);
  };
  for (const FlowSample& s : samples) {
    i0.push_back(ImageToTensor(s.image0));
    i1.push_back(ImageToTensor(s.image1));
    cv::Mat f = s.flow.isContinuous() ? s.flow : s.flow.clone();
    fl.push_back(torch::from_blob(f.data, {f.rows, f.cols, 2}, torch::kFloat32).clone().permute({2, 0, 1}));
    va.push_back(mask(s.valid));
    vi.push_back(mask(s.Visible()));
  }
  return {torch::stack(i0), torch::stack(i1), torch::stack(fl), torch::stack(va), torch::stack(vi)};
}

}  // namespace rgm
