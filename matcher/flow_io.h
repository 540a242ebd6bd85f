// Flow files: Middlebury .flo (read/write), KITTI 16-bit PNG (read), PFM
// (read), and a colour coding of flow for pictures.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace rgm {

// CV_32FC2. Throws UserError naming the file when it is not a valid .flo.
cv::Mat ReadFlo(const std::string& path);
void WriteFlo(const std::string& path, const cv::Mat& flow);
// KITTI: u = (R - 2^15) / 64, v = (G - 2^15) / 64, valid = B > 0.
cv::Mat ReadKittiFlow(const std::string& path, cv::Mat* valid);
// PFM (as FlyingThings3D / Sintel depth): CV_32FC1 or CV_32FC3, top row first.
cv::Mat ReadPfm(const std::string& path);
// CV_32FC1 or CV_32FC3, little-endian.
void WritePfm(const std::string& path, const cv::Mat& m);
// Middlebury colour wheel, magnitudes normalised by max_flow (<= 0: auto). BGR.
cv::Mat FlowToColor(const cv::Mat& flow, double max_flow = -1.0);

}  // namespace rgm
