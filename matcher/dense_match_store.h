// A dense matcher that keeps every pair's dense match on disk and reuses it:
// for tuning what comes after the network (sampling, refinement, anchors) on
// the same flows without running the network again. Files are keyed by the
// image names and the inner matcher's description, so other weights or
// settings never reuse them.
#pragma once

#include <string>

#include "matcher/dense_matcher.h"

namespace rgm {

class StoredDenseMatcher : public DenseMatcherInterface {
 public:
  StoredDenseMatcher(DenseMatcherInterface* inner, std::string folder);
  DenseMatch Match(const ImageView& a, const ImageView& b) override;
  std::string Describe() const override { return inner_->Describe(); }
  void SetFullResolution(bool full) override { inner_->SetFullResolution(full); }
  cv::Mat LocalFeatures(const ImageView& image) override { return inner_->LocalFeatures(image); }
  double CertaintyThreshold() const override { return inner_->CertaintyThreshold(); }
  int WorkingMaxSide() const override { return inner_->WorkingMaxSide(); }
  bool MatchesAnyImage() const override { return inner_->MatchesAnyImage(); }
  int hits() const { return hits_; }

 private:
  DenseMatcherInterface* inner_;
  std::string folder_;
  int hits_ = 0;
};

}  // namespace rgm
