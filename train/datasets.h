// Training data: sources of FlowSamples (synthetic generators and readers of
// real datasets), their weighted mixture, GMFlow-style augmentation, and the
// conversion of samples to batches.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <random>
#include <string>
#include <vector>

#include "synth/flow_sample.h"

namespace rgm {

class FlowSource {
 public:
  virtual ~FlowSource() = default;
  // A sample of exactly the crop size the source was made for.
  virtual FlowSample Sample(std::mt19937& rng) = 0;
  virtual std::string Name() const = 0;
};

// Draws from the sources in proportion to their weights.
class MixedSource : public FlowSource {
 public:
  void Add(std::shared_ptr<FlowSource> source, double weight);
  FlowSample Sample(std::mt19937& rng) override;
  std::string Name() const override;
  bool empty() const { return sources_.empty(); }

 private:
  std::vector<std::shared_ptr<FlowSource>> sources_;
  std::vector<double> weights_;
};

struct AugmentOptions {
  double brightness = 0.4;       // colour jitter ranges, as GMFlow
  double contrast = 0.4;
  double saturation = 0.4;
  double hue = 0.5 / 3.14;
  double asymmetric_prob = 0.2;  // jitter the two images independently
  double eraser_prob = 0.5;      // grey rectangles in the target
  double noise_std = 0.02;       // Gaussian noise (fraction of 255), max
  double swap_prob = 0.0;        // not used for one-way ground truth
};

// Photometric augmentation and random erasing, in place.
void PhotometricAugment(FlowSample& sample, std::mt19937& rng, const AugmentOptions& options = {});

struct SpatialAugmentOptions {
  int crop_height = 256;
  int crop_width = 320;
  double min_log2_scale = -0.2;  // random scaling before the crop, log2
  double max_log2_scale = 0.5;
  double stretch_prob = 0.8;     // anisotropic scaling
  double max_log2_stretch = 0.2;
  double hflip_prob = 0.5;
  bool sparse = false;           // ground truth is sparse (KITTI, MegaDepth): resize by nearest
};

// Random scale, flip and crop of a sample of any size to the crop size
// (padding with invalid pixels when the image is smaller).
FlowSample SpatialAugment(const FlowSample& sample, std::mt19937& rng, const SpatialAugmentOptions& options);

struct FlowBatch {
  torch::Tensor image0;  // [B, 3, H, W] float in [0, 1]
  torch::Tensor image1;  // [B, 3, H, W]
  torch::Tensor flow;    // [B, 2, H, W]
  torch::Tensor valid;   // [B, H, W] float 0/1: flow known (loss mask)
  torch::Tensor visible; // [B, H, W] float 0/1: seen in the target (the mask P)
};

FlowBatch ToBatch(const std::vector<FlowSample>& samples);
// [3, H, W] float in [0, 1] from an RGB CV_8UC3 image, and back.
torch::Tensor ImageToTensor(const cv::Mat& rgb);
cv::Mat TensorToImage(const torch::Tensor& chw);

}  // namespace rgm
