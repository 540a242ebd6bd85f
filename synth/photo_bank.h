// A bank of natural photographs used as textures for synthetic training
// pairs (homography pairs, textures of rendered scenes).
#pragma once

#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "synth/flow_sample.h"

namespace rgm {

struct PhotoBankOptions {
  // Longer side of every photo after loading (memory bound).
  int max_side = 1600;
  // Photos smaller than this on their shorter side are skipped.
  int min_side = 320;
  // Photos whose file name contains one of these are left out (held out for
  // validation, or known to be abstract art).
  std::vector<std::string> exclude;
};

class PhotoBank {
 public:
  // Loads every image under the folders (recursively). A folder holding
  // several sizes of one picture (KDE wallpapers: contents/images/WxH.*)
  // contributes its largest only. Throws UserError when nothing loads.
  PhotoBank(const std::vector<std::string>& folders, const PhotoBankOptions& options = {});
  // A bank over given images (tests).
  explicit PhotoBank(std::vector<cv::Mat> photos);

  size_t size() const { return photos_.size(); }
  // RGB, 8-bit.
  const cv::Mat& photo(size_t i) const { return photos_[i]; }
  const cv::Mat& Random(std::mt19937& rng) const;
  const std::vector<std::string>& names() const { return names_; }

 private:
  std::vector<cv::Mat> photos_;
  std::vector<std::string> names_;
};

// The photo folders that scripts/install_training_data.sh installs.
std::vector<std::string> DefaultPhotoFolders();

// A maker of training pairs from the photographs of a bank, with its options
// (homography pairs, moving layers): each kind defines Sample for its
// options (synth/homography_pairs.h, synth/layer_pairs.h).
template <typename Options>
class PhotoPairGenerator {
 public:
  PhotoPairGenerator(const PhotoBank* bank, Options options) : bank_(bank), options_(std::move(options)) {}
  FlowSample Sample(std::mt19937& rng) const;

 private:
  const PhotoBank* bank_;
  Options options_;
};

}  // namespace rgm
