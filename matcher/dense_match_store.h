// A dense matcher that keeps every pair's dense match on disk and reuses it:
// for tuning what comes after the network (sampling, refinement, anchors) on
// the same flows without running the network again. Files are named by a
// stable hash (FNV-1a) of the image names and the inner matcher's
// Fingerprint(), so other weights or settings never reuse them and another
// build or machine does. A match is kept in the form the inner matcher gave
// (full-resolution or working maps), so a reused one looks up the same
// values. Every other call goes to the inner matcher.
#pragma once

#include <string>

#include "matcher/dense_matcher.h"

namespace rgm {

class StoredDenseMatcher : public DenseMatcherInterface {
 public:
  StoredDenseMatcher(DenseMatcherInterface* inner, std::string folder);
  DenseMatch Match(const ImageView& a, const ImageView& b) override;
  std::string Describe() const override { return inner_->Describe(); }
  std::string Fingerprint() const override { return inner_->Fingerprint(); }
  void SetFullResolution(bool full) override { inner_->SetFullResolution(full); }
  cv::Mat LocalFeatures(const ImageView& image) override { return inner_->LocalFeatures(image); }
  bool HasLocalFeatures() const override { return inner_->HasLocalFeatures(); }
  double CertaintyThreshold() const override { return inner_->CertaintyThreshold(); }
  int WorkingMaxSide() const override { return inner_->WorkingMaxSide(); }
  bool MatchesAnyImage() const override { return inner_->MatchesAnyImage(); }
  std::string PrecisionName() const override { return inner_->PrecisionName(); }
  bool AdoptPrecision(const std::string& precision) override { return inner_->AdoptPrecision(precision); }
  // The file a pair's dense match is kept in.
  std::string PathOf(const std::string& name_a, const std::string& name_b) const;
  int hits() const { return hits_; }

 private:
  DenseMatcherInterface* inner_;
  std::string folder_;
  int hits_ = 0;
};

}  // namespace rgm
