// Flow evaluation of a matcher against ground truth, the computing behind
// `rgm eval flow`: ground truth from a homography, the end-point error per
// pixel, AEPE / PCK over a pair or over held-out synthetic pairs (weighted
// by valid pixels), how the certainty ranks the error, and the picture of
// ground truth, prediction and error.
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "matcher/dense_matcher.h"
#include "train/loss.h"

namespace rgm {

// Ground truth from a homography mapping image-1 pixels to image-2 pixels;
// `valid` where the target lies inside image 2.
cv::Mat FlowFromHomography(const cv::Mat& H, const cv::Size& size1, const cv::Size& size2, cv::Mat* valid);
// A 3x3 matrix from an OpenCV FileStorage file (XML/YAML), the first one in it.
cv::Mat ReadHomography(const std::string& path);

// |flow - gt| per pixel, CV_32F.
cv::Mat EndPointError(const cv::Mat& flow, const cv::Mat& gt);

struct FlowEvaluation {
  FlowMetrics metrics;       // of the matcher's flow
  FlowMetrics zero;          // of zero flow, the baseline
  CertaintyRanking ranking;  // of the matcher's certainty (pair evaluation only)
  cv::Mat epe;               // per pixel (pair evaluation only)
};

// One pair's match, image 1 -> image 2, against `gt` (CV_32FC2, image 1's size) where
// `valid` (CV_8U) is set; pixels are certain from `certain_from` (the
// matcher's CertaintyThreshold()).
FlowEvaluation EvaluateFlowPair(const DenseMatch& match, const cv::Mat& gt, const cv::Mat& valid, double certain_from);

// `pairs` held-out synthetic pairs (the training validation set's photos and
// seeds), metrics weighted by each pair's valid pixels.
FlowEvaluation EvaluateSyntheticFlow(DenseMatcherInterface& matcher, int pairs);

// image 1 | ground truth | prediction (one colour scale) over image 2 | - |
// error map (0-10 px, invalid ground truth in blue). BGR.
cv::Mat FlowEvaluationPicture(const cv::Mat& image1, const cv::Mat& image2, const cv::Mat& flow, const cv::Mat& gt,
                              const cv::Mat& valid, const cv::Mat& epe);

}  // namespace rgm
