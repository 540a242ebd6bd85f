// One training pair with dense ground truth: the common currency of every
// synthetic generator and dataset reader.
#pragma once

#include <opencv2/core.hpp>

namespace rgm {

struct FlowSample {
  cv::Mat image0;  // CV_8UC3 RGB, the reference
  cv::Mat image1;  // CV_8UC3 RGB, the target
  cv::Mat flow;    // CV_32FC2, reference pixel -> target pixel displacement
  cv::Mat valid;    // CV_8U, 1 where the flow is known: the loss mask
  // CV_8U, 1 where the reference pixel is seen in the target (the mask P:
  // not occluded, not out of frame); the uncertainty head's target. Empty:
  // the same as `valid` (sources whose ground truth exists only there).
  cv::Mat visible;

  // `visible`, or `valid` where the source gave no separate mask.
  const cv::Mat& Visible() const { return visible.empty() ? valid : visible; }
};

}  // namespace rgm
