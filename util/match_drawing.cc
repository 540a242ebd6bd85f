#include "util/match_drawing.h"

#include <opencv2/imgproc.hpp>

namespace rgm {

cv::Mat DrawMatches(const cv::Mat& a, const cv::Mat& b, const std::vector<Correspondence>& matches, int count) {
  const int h = std::max(a.rows, b.rows);
  cv::Mat canvas(h, a.cols + b.cols, CV_8UC3, cv::Scalar(0, 0, 0));
  a.copyTo(canvas(cv::Rect(0, 0, a.cols, a.rows)));
  b.copyTo(canvas(cv::Rect(a.cols, 0, b.cols, b.rows)));
  cv::cvtColor(canvas, canvas, cv::COLOR_RGB2BGR);
  const int thickness = std::max(1, (a.cols + b.cols) / 1200);
  const size_t step = matches.size() > static_cast<size_t>(count) && count > 0 ? matches.size() / count : 1;
  for (size_t i = 0; i < matches.size(); i += step) {
    const Correspondence& c = matches[i];
    // Red (low score) to green (high).
    const cv::Scalar colour(0, 255 * c.score, 255 * (1 - c.score));
    // OpenCV draws with pixel centres at integers, as the network counts.
    const cv::Point2f p(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
    const cv::Point2f q(FromColmapPixel(c.x2) + a.cols, FromColmapPixel(c.y2));
    cv::line(canvas, p, q, colour, thickness, cv::LINE_AA);
    cv::circle(canvas, p, 2 * thickness, colour, cv::FILLED, cv::LINE_AA);
    cv::circle(canvas, q, 2 * thickness, colour, cv::FILLED, cv::LINE_AA);
  }
  return canvas;
}

cv::Mat WarpImage(const cv::Mat& b, const cv::Mat& flow, const cv::Mat& certainty) {
  cv::Mat map(flow.size(), CV_32FC2);
  for (int y = 0; y < flow.rows; ++y)
    for (int x = 0; x < flow.cols; ++x) {
      const cv::Vec2f f = flow.at<cv::Vec2f>(y, x);
      map.at<cv::Vec2f>(y, x) = cv::Vec2f(x + f[0], y + f[1]);
    }
  cv::Mat warped;
  cv::remap(b, warped, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  for (int y = 0; y < warped.rows; ++y)
    for (int x = 0; x < warped.cols; ++x) {
      if (certainty.at<float>(y, x) < 0.5f) warped.at<cv::Vec3b>(y, x) *= 0.3;
    }
  cv::cvtColor(warped, warped, cv::COLOR_RGB2BGR);
  return warped;
}

}  // namespace rgm
