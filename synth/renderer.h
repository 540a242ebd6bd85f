// Ray-cast rendering of a Scene with a depth buffer, and the ground-truth
// flow between two views from depth and poses, as the RGM paper's
// TartanAir-Sampled recipe: p_t = K_t E_t E_r^-1 D_r K_r^-1 p_r (E the
// cam_from_world poses), valid where the forward-backward check
// |M_r + M_t|^2 < alpha1 (|M_r|^2 + |M_t|^2) + alpha2 holds.
#pragma once

#include <opencv2/core.hpp>

#include "synth/camera.h"
#include "synth/flow_sample.h"
#include "synth/scene.h"

namespace rgm {

struct RenderResult {
  cv::Mat image;  // CV_8UC3 RGB (2x2 supersampled)
  cv::Mat depth;  // CV_32F camera z at pixel centres, 0 where nothing is hit
};

RenderResult Render(const Scene& scene, const PinholeCamera& camera, bool supersample = true);

// Flow reference -> target from the reference depth: CV_32FC2, with
// `in_front` (CV_8U) marking pixels whose point has depth > 0 in the target.
cv::Mat FlowFromDepth(const cv::Mat& depth_ref, const PinholeCamera& ref, const PinholeCamera& tgt,
                      cv::Mat* in_front = nullptr);

// The forward-backward check of the paper (alpha1 = 0.05, alpha2 = 0.5):
// CV_8U, 1 where flow_fw is consistent with flow_bw sampled at p + flow_fw.
cv::Mat ForwardBackwardValid(const cv::Mat& flow_fw, const cv::Mat& flow_bw, double alpha1 = 0.05,
                             double alpha2 = 0.5);

// Renders both views and returns a FlowSample (reference = a) with the valid
// mask of the forward-backward check; `reverse`, when given, receives the
// sample of the other direction.
FlowSample RenderPair(const Scene& scene, const PinholeCamera& a, const PinholeCamera& b, FlowSample* reverse = nullptr,
                      bool supersample = true);

}  // namespace rgm
