#include "util/plot.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "util/image_io.h"

namespace rgm {
namespace {

std::string Label(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// Round tick positions between lo and hi (linear axes).
std::vector<double> Ticks(double lo, double hi) {
  const double raw = (hi - lo) / 6;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  }
  std::vector<double> t;
  for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) t.push_back(v);
  return t;
}

}  // namespace

void WriteLinePlot(const std::vector<PlotSeries>& series, const PlotOptions& o, const std::string& path) {
  const int W = o.width, H = o.height, L = 70, R = 20, T = 40, B = 55;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  auto fy = [&](double v) { return o.log_y ? std::log10(std::max(v, 1e-6)) : v; };
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const auto& s : series) {
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, fy(s.y[i])), y1 = std::max(y1, fy(s.y[i]));
    }
  }
  if (!std::isnan(o.x_min)) x0 = o.x_min;
  if (!std::isnan(o.x_max)) x1 = o.x_max;
  if (!std::isnan(o.y_min)) y0 = fy(o.y_min);
  if (!std::isnan(o.y_max)) y1 = fy(o.y_max);
  if (!(x1 > x0)) x0 = 0, x1 = 1;
  if (!(y1 > y0)) y1 = y0 + (o.log_y ? 0.5 : 1.0);
  auto px = [&](double x, double y) {
    return cv::Point(static_cast<int>(L + (x - x0) / (x1 - x0) * (W - L - R)),
                     static_cast<int>(T + (y1 - fy(y)) / (y1 - y0) * (H - T - B)));
  };
  const cv::Scalar grid(225, 225, 225), black(0, 0, 0);
  // Horizontal grid: 1-2-5 per decade (log) or round steps (linear).
  std::vector<double> yt;
  if (o.log_y) {
    for (int e = static_cast<int>(std::floor(y0)); e <= static_cast<int>(std::ceil(y1)); ++e) {
      for (int m : {1, 2, 5}) {
        const double v = m * std::pow(10.0, e);
        if (std::log10(v) >= y0 && std::log10(v) <= y1) yt.push_back(v);
      }
    }
  } else {
    yt = Ticks(y0, y1);
  }
  for (double v : yt) {
    const int y = px(x0, v).y;
    cv::line(img, cv::Point(L, y), cv::Point(W - R, y), grid);
    cv::putText(img, Label(v), cv::Point(5, y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, black);
  }
  for (double v : Ticks(x0, x1)) {
    const int x = px(v, o.log_y ? std::pow(10.0, y0) : y0).x;
    cv::line(img, cv::Point(x, T), cv::Point(x, H - B), grid);
    cv::putText(img, Label(v), cv::Point(x - 10, H - B + 15), cv::FONT_HERSHEY_SIMPLEX, 0.4, black);
  }
  cv::rectangle(img, cv::Point(L, T), cv::Point(W - R, H - B), black);
  // Clip the curves to the frame.
  cv::Mat frame = img(cv::Rect(L, T, W - L - R + 1, H - T - B + 1));
  const cv::Point offset(-L, -T);
  for (const auto& s : series) {
    cv::Point last(-1, -1);
    bool have = false;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      const cv::Point p = px(s.x[i], s.y[i]) + offset;
      if (have) cv::line(frame, last, p, s.colour, s.thickness, cv::LINE_AA);
      if (s.markers) cv::circle(frame, p, 3, s.colour, cv::FILLED);
      last = p;
      have = true;
    }
  }
  cv::putText(img, o.title, cv::Point(L, 25), cv::FONT_HERSHEY_SIMPLEX, 0.6, black, 1);
  // Legend: one line per series in a box at the lower right of the frame.
  int widest = 0;
  for (const auto& s : series) {
    int baseline = 0;
    widest = std::max(widest, cv::getTextSize(s.label, cv::FONT_HERSHEY_SIMPLEX, 0.5, 1, &baseline).width);
  }
  if (!series.empty()) {
    const int lh = 20, bw = widest + 40, bh = lh * static_cast<int>(series.size()) + 10;
    const cv::Point corner(W - R - bw - 10, H - B - bh - 10);
    cv::rectangle(img, corner, corner + cv::Point(bw, bh), cv::Scalar(255, 255, 255), cv::FILLED);
    cv::rectangle(img, corner, corner + cv::Point(bw, bh), grid);
    for (size_t k = 0; k < series.size(); ++k) {
      const int y = corner.y + 15 + lh * static_cast<int>(k);
      cv::line(img, cv::Point(corner.x + 8, y - 4), cv::Point(corner.x + 28, y - 4), series[k].colour, 2);
      cv::putText(img, series[k].label, cv::Point(corner.x + 34, y), cv::FONT_HERSHEY_SIMPLEX, 0.5, black);
    }
  }
  cv::putText(img, o.x_label, cv::Point(L, H - 12), cv::FONT_HERSHEY_SIMPLEX, 0.5, black);
  if (!o.y_label.empty()) cv::putText(img, o.y_label, cv::Point(L + 5, T + 15), cv::FONT_HERSHEY_SIMPLEX, 0.45, black);
  cv::Mat bgr;
  cv::cvtColor(img, bgr, cv::COLOR_RGB2BGR);
  WriteImage(path, bgr);
}

}  // namespace rgm
