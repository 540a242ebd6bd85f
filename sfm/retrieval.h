// Retrieval pairing: which images to match when exhaustive matching (N^2
// pairs) is too slow. Each image gets a global descriptor aggregated from
// local features (the matcher's own 1/8-scale features: nothing to
// download) over a vocabulary clustered from the collection itself: a
// tf-idf bag of words (as vocabulary trees score) beside VLAD (Jegou et al.;
// intra-normalised, signed square root -- the aggregation NetVLAD learns,
// here unlearned), each half of unit length. Each image is then paired with
// its K most similar images (cosine), and optionally with its neighbours in
// name order, as COLMAP's vocabulary-tree and sequential matchers do.
#pragma once

#include <opencv2/core.hpp>
#include <utility>
#include <vector>

namespace rgm {

struct RetrievalOptions {
  int num_neighbors = 10;         // most similar images paired with each image
  int sequential_neighbors = 0;   // also the next S images in name order
  int vocabulary_size = 32;       // VLAD clusters
  int features_per_image = 1000;  // local features per image used to cluster
  int seed = 0;                   // k-means initialisation

  // Each bad value a UserError naming its --Retrieval.* flag; commands call
  // it after parsing, GlobalDescriptors and RetrievalPairs again.
  void Check() const;
};

// Global descriptors (one row per image, L2-normalised, CV_32F) from each
// image's local features (rows of CV_32F, one column per channel; any count).
// Deterministic for given inputs and options.
cv::Mat GlobalDescriptors(const std::vector<cv::Mat>& local_features, const RetrievalOptions& options);

// Pairs (i, j), i < j, of each image with its num_neighbors most similar
// others (ties to the lower index) and its sequential_neighbors successors in
// `order` (image indices in name order; empty: 0..N-1). No image with itself,
// no pair twice; sorted.
std::vector<std::pair<int, int>> RetrievalPairs(const cv::Mat& descriptors, const RetrievalOptions& options,
                                                const std::vector<int>& order = {});

}  // namespace rgm
