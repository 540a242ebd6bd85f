// Pictures of matches: side-by-side lines and a warped image (BGR outputs).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "util/correspondence.h"

namespace rgm {

// a, b: RGB8. Lines for up to `count` matches (evenly chosen), coloured by score.
cv::Mat DrawMatches(const cv::Mat& a, const cv::Mat& b, const std::vector<Correspondence>& matches, int count);
// b warped into a's frame by flow a->b; pixels with certainty < 0.5 dimmed.
cv::Mat WarpImage(const cv::Mat& b, const cv::Mat& flow_ab, const cv::Mat& certainty_ab);

}  // namespace rgm
