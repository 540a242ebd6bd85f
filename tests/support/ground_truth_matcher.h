// A "dense matcher" that returns the exact flows of a rendered synthetic
// scene (from depth and poses, forward-backward checked), so the pipeline
// after the network can be tested on correspondences true by construction.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "matcher/dense_matcher.h"
#include "sfm/model_io.h"
#include "synth/renderer.h"

namespace rgm::testing {

struct SyntheticDataset {
  Scene scene;
  std::vector<PinholeCamera> cameras;
  std::vector<std::string> names;      // image file names, index-aligned with cameras
  std::vector<cv::Mat> depths;         // rendered depth per image
  Model ground_truth;                  // COLMAP model of the true cameras (PINHOLE)
};

// Renders the scene from every camera into image_folder (PNG) and returns
// the dataset with its ground truth.
SyntheticDataset RenderDataset(const Scene& scene, const std::vector<PinholeCamera>& cameras,
                               const std::string& image_folder);

class GroundTruthMatcher : public DenseMatcherInterface {
 public:
  explicit GroundTruthMatcher(const SyntheticDataset* dataset) : dataset_(dataset) {}
  DenseMatch Match(const ImageView& a, const ImageView& b) override;
  std::string Describe() const override { return "ground truth (synthetic)"; }
  std::string Fingerprint() const override { return Describe(); }
  void SetFullResolution(bool) override {}
  cv::Mat LocalFeatures(const ImageView& image) override { NoLocalFeatures(*this, image); }
  bool HasLocalFeatures() const override { return false; }
  double CertaintyThreshold() const override { return 0.5; }
  int WorkingMaxSide() const override { return 0; }
  bool MatchesAnyImage() const override { return false; }  // knows the rendered images only
  std::string PrecisionName() const override { return ""; }
  bool AdoptPrecision(const std::string&) override { return false; }

 private:
  int IndexOf(const std::string& name) const;
  const SyntheticDataset* dataset_;
};

}  // namespace rgm::testing
