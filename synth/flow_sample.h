// One training pair with dense ground truth: the common currency of every
// synthetic generator and dataset reader.
#pragma once

#include <opencv2/core.hpp>

namespace rgm {

struct FlowSample {
  cv::Mat image0;  // CV_8UC3 RGB, the reference
  cv::Mat image1;  // CV_8UC3 RGB, the target
  cv::Mat flow;    // CV_32FC2, reference pixel -> target pixel displacement
  cv::Mat valid;   // CV_8U, 1 where the flow is known (the mask P)
};

}  // namespace rgm
