// Homography helpers shared by the alignment's files (matcher/alignment*.cc
// only): points mapped, local scale and turn of a homography, the overlap of
// two frames, the plausibility gate, the robust fit, the feature detector.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <utility>
#include <vector>

#include "matcher/alignment.h"

namespace rgm::alignment_internal {

cv::Point2d Apply(const cv::Matx33d& h, const cv::Point2d& p);
std::vector<cv::Point2f> Corners(const cv::Size& s);
std::pair<cv::Point2d, cv::Point2d> LocalJacobian(const cv::Matx33d& h, const cv::Point2d& p);
double LocalScale(const cv::Matx33d& h, const cv::Point2d& p);
double LocalRotationDeg(const cv::Matx33d& h, const cv::Point2d& p);
std::vector<cv::Point2f> Overlap(const cv::Size& frame, const cv::Size& other, const cv::Matx33d& frame_from_other);
cv::Point2f Centroid(const std::vector<cv::Point2f>& points);
bool Plausible(const cv::Matx33d& a_from_b, const cv::Size& size_a, const cv::Size& size_b, double max_scale);
AlignmentHypothesis FitHomography(const std::vector<cv::Point2f>& pa, const std::vector<cv::Point2f>& pb,
                                  double threshold, const std::string& source);
cv::Ptr<cv::Feature2D> MakeDetector(const AlignmentOptions& o);

}  // namespace rgm::alignment_internal
