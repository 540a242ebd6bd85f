#include "sfm/retrieval.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>

#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

// Rows scaled to unit length (zero rows stay zero).
void NormaliseRows(cv::Mat* m) {
  for (int r = 0; r < m->rows; ++r) {
    cv::Mat row = m->row(r);
    const double n = cv::norm(row);
    if (n > 0) row /= n;
  }
}

// Evenly spaced rows of `m`, at most `count` (deterministic subsampling).
cv::Mat EvenRows(const cv::Mat& m, int count) {
  if (m.rows <= count) return m;
  cv::Mat out(count, m.cols, m.type());
  for (int i = 0; i < count; ++i) m.row(static_cast<int>(static_cast<int64_t>(i) * m.rows / count)).copyTo(out.row(i));
  return out;
}

}  // namespace

void RetrievalOptions::Check() const {
  CheckOption(num_neighbors >= 0, "Retrieval.num_neighbors", num_neighbors, "must not be negative");
  CheckOption(sequential_neighbors >= 0, "Retrieval.sequential_neighbors", sequential_neighbors,
              "must not be negative");
  CheckOption(num_neighbors + sequential_neighbors > 0, "Retrieval.num_neighbors", num_neighbors,
              "must be positive while --Retrieval.sequential_neighbors is 0 (no pairs otherwise)");
  CheckOption(vocabulary_size >= 1, "Retrieval.vocabulary_size", vocabulary_size, "must be at least 1");
  CheckOption(features_per_image >= 1, "Retrieval.features_per_image", features_per_image, "must be at least 1");
}

cv::Mat GlobalDescriptors(const std::vector<cv::Mat>& local_features, const RetrievalOptions& o) {
  o.Check();
  RGM_CHECK(!local_features.empty()) << "no images";
  const int dims = local_features.front().cols;
  // Vocabulary: k-means over evenly spaced unit-length features of every image.
  std::vector<cv::Mat> unit(local_features.size());
  cv::Mat samples;
  for (size_t i = 0; i < local_features.size(); ++i) {
    RGM_CHECK(local_features[i].type() == CV_32F && local_features[i].cols == dims) << "local features of image " << i;
    unit[i] = local_features[i].clone();
    NormaliseRows(&unit[i]);
    samples.push_back(EvenRows(unit[i], o.features_per_image));
  }
  const int k = std::max(1, std::min(o.vocabulary_size, samples.rows));
  cv::Mat labels, centres;
  cv::RNG& rng = cv::theRNG();
  const cv::RNG saved = rng;
  rng.state = static_cast<uint64_t>(o.seed) * 0x9E3779B97F4A7C15ull + 1;
  cv::kmeans(samples, k, labels, cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 50, 1e-4), 1,
             cv::KMEANS_PP_CENTERS, centres);
  rng = saved;
  // Per image: which word each feature falls in (nearest centre).
  const int n = static_cast<int>(local_features.size());
  std::vector<std::vector<int>> words(unit.size());
  std::vector<int> images_with_word(k, 0);
  for (size_t i = 0; i < unit.size(); ++i) {
    std::vector<char> has(k, 0);
    words[i].resize(unit[i].rows);
    for (int r = 0; r < unit[i].rows; ++r) {
      const float* f = unit[i].ptr<float>(r);
      int best = 0;
      double best_d = 1e300;
      for (int c = 0; c < k; ++c) {
        const float* m = centres.ptr<float>(c);
        double d = 0;
        for (int j = 0; j < dims; ++j) d += (f[j] - m[j]) * (f[j] - m[j]);
        if (d < best_d) best_d = d, best = c;
      }
      words[i][r] = best;
      has[best] = 1;
    }
    for (int c = 0; c < k; ++c) images_with_word[c] += has[c];
  }
  // Two halves, each unit length: the bag of words (tf-idf, square-rooted, as
  // vocabulary trees score) -- which kinds of texture an image has -- and
  // VLAD -- how its features sit within each word: residuals to the centre
  // summed per word, each block normalised (intra-normalisation), signed
  // square root.
  cv::Mat out = cv::Mat::zeros(n, k + k * dims, CV_32F);
  for (int i = 0; i < n; ++i) {
    cv::Mat bow = out.row(i).colRange(0, k), vlad = out.row(i).colRange(k, k + k * dims);
    float* b = bow.ptr<float>();
    float* v = vlad.ptr<float>();
    for (int r = 0; r < unit[i].rows; ++r) {
      const int w = words[i][r];
      b[w] += 1.0f;
      const float* f = unit[i].ptr<float>(r);
      const float* m = centres.ptr<float>(w);
      for (int j = 0; j < dims; ++j) v[w * dims + j] += f[j] - m[j];
    }
    for (int c = 0; c < k; ++c) {
      const double idf = std::log(static_cast<double>(n + 1) / (images_with_word[c] + 1)) + 1e-3;
      b[c] = static_cast<float>(std::sqrt(b[c] / std::max(1, unit[i].rows)) * idf);
      cv::Mat block(1, dims, CV_32F, v + c * dims);
      const double norm = cv::norm(block);
      if (norm > 0) block /= norm;
    }
    for (int j = 0; j < k * dims; ++j) v[j] = std::copysign(std::sqrt(std::abs(v[j])), v[j]);
    for (cv::Mat half : {bow, vlad}) {
      const double norm = cv::norm(half);
      if (norm > 0) half /= norm * std::sqrt(2.0);
    }
  }
  return out;
}

std::vector<std::pair<int, int>> RetrievalPairs(const cv::Mat& descriptors, const RetrievalOptions& o,
                                                const std::vector<int>& order) {
  o.Check();
  const int n = descriptors.rows;
  RGM_CHECK(order.empty() || static_cast<int>(order.size()) == n) << "order must list every image";
  std::set<std::pair<int, int>> pairs;
  const cv::Mat similarity = descriptors * descriptors.t();
  for (int i = 0; i < n; ++i) {
    std::vector<int> others;
    for (int j = 0; j < n; ++j) {
      if (j != i) others.push_back(j);
    }
    const int take = std::min<int>(o.num_neighbors, static_cast<int>(others.size()));
    std::partial_sort(others.begin(), others.begin() + take, others.end(), [&](int a, int b) {
      const float sa = similarity.at<float>(i, a), sb = similarity.at<float>(i, b);
      return sa != sb ? sa > sb : a < b;
    });
    for (int t = 0; t < take; ++t) pairs.insert(std::minmax(i, others[t]));
  }
  std::vector<int> sequence = order;
  if (sequence.empty()) {
    sequence.resize(n);
    std::iota(sequence.begin(), sequence.end(), 0);
  }
  for (int p = 0; p < n; ++p) {
    for (int s = 1; s <= o.sequential_neighbors && p + s < n; ++s) {
      if (sequence[p] != sequence[p + s]) pairs.insert(std::minmax(sequence[p], sequence[p + s]));
    }
  }
  return {pairs.begin(), pairs.end()};
}

}  // namespace rgm
