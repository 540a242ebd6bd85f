#include "matcher/flow_io.h"

#include <cmath>
#include <fstream>
#include <opencv2/imgproc.hpp>

#include "util/image_io.h"
#include "util/logging.h"

namespace rgm {

cv::Mat ReadFlo(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": flow file cannot be read";
  float magic = 0;
  int32_t w = 0, h = 0;
  in.read(reinterpret_cast<char*>(&magic), 4);
  in.read(reinterpret_cast<char*>(&w), 4);
  in.read(reinterpret_cast<char*>(&h), 4);
  if (!in || magic != 202021.25f) RGM_USER_ERROR << path << ": not a Middlebury .flo file";
  if (w <= 0 || h <= 0 || w > 100000 || h > 100000) RGM_USER_ERROR << path << ": bad .flo size " << w << "x" << h;
  cv::Mat flow(h, w, CV_32FC2);
  in.read(reinterpret_cast<char*>(flow.data), static_cast<std::streamsize>(w) * h * 8);
  if (!in) RGM_USER_ERROR << path << ": truncated .flo file";
  return flow;
}

void WriteFlo(const std::string& path, const cv::Mat& flow) {
  RGM_CHECK(flow.type() == CV_32FC2) << "WriteFlo expects CV_32FC2";
  std::ofstream out(path, std::ios::binary);
  if (!out) RGM_USER_ERROR << path << ": cannot write flow file";
  const float magic = 202021.25f;
  const int32_t w = flow.cols, h = flow.rows;
  out.write(reinterpret_cast<const char*>(&magic), 4);
  out.write(reinterpret_cast<const char*>(&w), 4);
  out.write(reinterpret_cast<const char*>(&h), 4);
  cv::Mat c = flow.isContinuous() ? flow : flow.clone();
  out.write(reinterpret_cast<const char*>(c.data), static_cast<std::streamsize>(w) * h * 8);
  if (!out) RGM_USER_ERROR << path << ": error writing flow file";
}

cv::Mat ReadKittiFlow(const std::string& path, cv::Mat* valid) {
  cv::Mat raw = ReadImage(path);
  if (raw.depth() != CV_16U || raw.channels() != 3) RGM_USER_ERROR << path << ": not a KITTI 16-bit RGB flow PNG";
  cv::Mat flow(raw.size(), CV_32FC2);
  if (valid) *valid = cv::Mat::zeros(raw.size(), CV_8U);
  for (int y = 0; y < raw.rows; ++y) {
    for (int x = 0; x < raw.cols; ++x) {
      const cv::Vec3w p = raw.at<cv::Vec3w>(y, x);  // OpenCV order: B, G, R
      flow.at<cv::Vec2f>(y, x) = cv::Vec2f((p[2] - 32768.0f) / 64.0f, (p[1] - 32768.0f) / 64.0f);
      if (valid) valid->at<uint8_t>(y, x) = p[0] > 0 ? 1 : 0;
    }
  }
  return flow;
}

cv::Mat ReadPfm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": PFM file cannot be read";
  std::string kind;
  int w = 0, h = 0;
  double scale = 0;
  in >> kind >> w >> h >> scale;
  in.get();
  if ((kind != "PF" && kind != "Pf") || w <= 0 || h <= 0) RGM_USER_ERROR << path << ": not a PFM file";
  const int channels = kind == "PF" ? 3 : 1;
  cv::Mat m(h, w, channels == 3 ? CV_32FC3 : CV_32FC1);
  const bool little = scale < 0;
  for (int y = h - 1; y >= 0; --y) {  // bottom row first on disk
    in.read(reinterpret_cast<char*>(m.ptr<float>(y)), static_cast<std::streamsize>(w) * channels * 4);
  }
  if (!in) RGM_USER_ERROR << path << ": truncated PFM file";
  if (!little) {
    for (int y = 0; y < h; ++y) {
      auto* p = reinterpret_cast<uint32_t*>(m.ptr<float>(y));
      for (int i = 0; i < w * channels; ++i) p[i] = __builtin_bswap32(p[i]);
    }
  }
  return m;
}

void WritePfm(const std::string& path, const cv::Mat& m) {
  RGM_CHECK(m.type() == CV_32FC1 || m.type() == CV_32FC3) << "WritePfm: CV_32FC1 or CV_32FC3 only";
  std::ofstream out(path, std::ios::binary);
  if (!out) RGM_USER_ERROR << path << ": cannot write";
  out << (m.channels() == 3 ? "PF" : "Pf") << "\n" << m.cols << " " << m.rows << "\n-1\n";
  for (int y = m.rows - 1; y >= 0; --y) {
    out.write(reinterpret_cast<const char*>(m.ptr<float>(y)), static_cast<std::streamsize>(m.cols) * m.channels() * 4);
  }
  if (!out) RGM_USER_ERROR << path << ": write failed";
}

cv::Mat FlowToColor(const cv::Mat& flow, double max_flow) {
  cv::Mat out(flow.size(), CV_8UC3);
  if (max_flow <= 0) {
    max_flow = 1.0;
    for (int y = 0; y < flow.rows; ++y)
      for (int x = 0; x < flow.cols; ++x) {
        const cv::Vec2f f = flow.at<cv::Vec2f>(y, x);
        if (std::isfinite(f[0]) && std::isfinite(f[1])) max_flow = std::max<double>(max_flow, std::hypot(f[0], f[1]));
      }
  }
  cv::Mat hsv(flow.size(), CV_8UC3);
  for (int y = 0; y < flow.rows; ++y) {
    for (int x = 0; x < flow.cols; ++x) {
      const cv::Vec2f f = flow.at<cv::Vec2f>(y, x);
      const double angle = std::atan2(-f[1], -f[0]) / M_PI;  // (-1, 1]
      const double mag = std::min(1.0, std::hypot(f[0], f[1]) / max_flow);
      hsv.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>((angle + 1.0) * 89.5), static_cast<uint8_t>(255 * mag), 255);
    }
  }
  cv::cvtColor(hsv, out, cv::COLOR_HSV2BGR);
  return out;
}

}  // namespace rgm
