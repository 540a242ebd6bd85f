// The alignment's matches: the features of each image, descriptor matching
// and its seeds, and the predicted (seeded or grown) dense matches composed
// from them.
#include "matcher/alignment.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>
#include <unordered_set>
#include <limits>
#include <ATen/Parallel.h>
#include <torch/torch.h>

#include "util/image_io.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/profile.h"

#include "matcher/alignment_internal.h"
#include "matcher/local_geometry.h"
#include "matcher/masks.h"

namespace rgm {

// Features per image (SIFT by default), those on masked pixels dropped.
PairAligner::Features PairAligner::Detect(const cv::Mat& pixels, const cv::Mat& mask) const {
  Features f;
  cv::Mat grey = ToRgb8(pixels);
  cv::cvtColor(grey, grey, cv::COLOR_RGB2GRAY);
  const double s = std::min(1.0, static_cast<double>(options_.feature_image_size) / std::max(grey.cols, grey.rows));
  if (s < 1.0) cv::resize(grey, grey, cv::Size(), s, s, cv::INTER_AREA);
  const double fx = static_cast<double>(grey.cols) / pixels.cols;
  const double fy = static_cast<double>(grey.rows) / pixels.rows;
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  alignment_internal::MakeDetector(options_)->detectAndCompute(grey, cv::noArray(), keypoints, descriptors);
  for (size_t n = 0; n < keypoints.size(); ++n) {
    const cv::KeyPoint& k = keypoints[n];
    const cv::Point2f p(static_cast<float>((k.pt.x + 0.5) / fx - 0.5), static_cast<float>((k.pt.y + 0.5) / fy - 0.5));
    if (!Unmasked(mask, ToColmapPixel(p.x), ToColmapPixel(p.y))) continue;
    f.points.push_back(p);
    f.sizes.push_back(static_cast<float>(k.size / std::sqrt(fx * fy)));
    f.angles.push_back(k.angle);
    if (!mask.empty()) f.descriptors.push_back(descriptors.row(static_cast<int>(n)));
  }
  if (mask.empty()) f.descriptors = descriptors;
  if (f.descriptors.type() == CV_32F) {
    // RootSIFT (Arandjelovic and Zisserman; COLMAP's default): the square root of the L1-normalised
    // descriptor, of unit length, so that dot products rank as distances do.
    for (int r = 0; r < f.descriptors.rows; ++r) {
      float* d = f.descriptors.ptr<float>(r);
      double sum = 0;
      for (int c = 0; c < f.descriptors.cols; ++c) sum += std::abs(d[c]);
      const double inv = sum > 0 ? 1.0 / sum : 0.0;
      for (int c = 0; c < f.descriptors.cols; ++c) d[c] = static_cast<float>(std::sqrt(std::abs(d[c]) * inv));
    }
  }
  return f;
}

std::string PairAligner::FeaturesKey(const std::string& name, const cv::Size& size) {
  std::ostringstream key;
  key << name << '\n' << size.width << 'x' << size.height;
  return key.str();
}

// Kept by name and size for the image's next pairs.
std::shared_ptr<const PairAligner::Features> PairAligner::FeaturesOf(const ImageView& image) {
  const auto detect = [&] {
    ProfileScope scope("./features");
    return Detect(image.pixels, mask_of_ && !image.name.empty() ? mask_of_(image.name) : cv::Mat());
  };
  if (image.name.empty()) return std::make_shared<const Features>(detect());
  return features_.Get(FeaturesKey(image.name, image.pixels.size()), detect);
}

void PairAligner::PrepareFeatures(const std::vector<FeatureSource>& images) {
  if (options_.features == AlignmentFeatures::kNone) return;
  std::vector<const FeatureSource*> todo;
  std::set<std::string> seen;
  for (const FeatureSource& image : images) {
    const std::string key = FeaturesKey(image.name, image.size);
    if (!image.name.empty() && seen.insert(key).second && !features_.Find(key)) todo.push_back(&image);
  }
  // No more than half the features cache holds (in the order given: the
  // pairs' order), so that none is dropped before its pairs use it.
  const int64_t per_image = std::max(1, options_.max_features) * int64_t{128 * 4 + 16};
  const size_t most = static_cast<size_t>(std::max<int64_t>(2, kFeaturesCacheBytes / 2 / per_image));
  if (todo.size() > most) todo.resize(most);
  if (todo.empty()) return;
  ProfileScope scope("./features");
  // Each thread holds one image's pixels at a time; OpenCV runs the
  // detector's own parallel loops inside this one serially.
  std::vector<Features> found(todo.size());
  std::vector<char> ok(todo.size(), 0);
  cv::parallel_for_(cv::Range(0, static_cast<int>(todo.size())), [&](const cv::Range& range) {
    for (int k = range.start; k < range.end; ++k) {
      try {
        found[k] = Detect(todo[k]->pixels(), todo[k]->mask ? todo[k]->mask() : cv::Mat());
        ok[k] = 1;
      } catch (const std::exception&) {
        // Left to FeaturesOf, which raises the image's error where a pair needs it.
      }
    }
  }, static_cast<double>(todo.size()));
  for (size_t k = 0; k < todo.size(); ++k) {
    if (ok[k]) features_.Put(FeaturesKey(todo[k]->name, todo[k]->size), std::move(found[k]));
  }
}

namespace {
// The columns of the k largest scores of each row of [n, m] (float32 or
// bfloat16), in no particular order: one pass a row, a candidate list of k
// (LibTorch's topk sorts a heap per row, ~3x slower here).
template <typename T>
std::vector<int> TopColumns(const torch::Tensor& scores, int k) {
  const int64_t n = scores.size(0), m = scores.size(1);
  TORCH_CHECK(k >= 1 && k <= 8 && k <= m, "TopColumns: 1 to 8 columns of at most the row's ", m, ", not ", k);
  const torch::Tensor c = scores.contiguous();
  const T* data = c.data_ptr<T>();
  std::vector<int> out(static_cast<size_t>(n * k));
  at::parallel_for(0, n, 64, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const T* row = data + i * m;
      float value[8];
      int column[8], held = 0, low = 0;  // low: the smallest held value's slot
      for (int64_t j = 0; j < m; ++j) {
        const float v = static_cast<float>(row[j]);
        if (held < k) {
          value[held] = v, column[held] = static_cast<int>(j);
          if (++held == k) {
            for (int t = 1; t < k; ++t) low = value[t] < value[low] ? t : low;
          }
          continue;
        }
        if (v <= value[low]) continue;
        value[low] = v, column[low] = static_cast<int>(j);
        for (int t = 0; t < k; ++t) low = value[t] < value[low] ? t : low;
      }
      for (int t = 0; t < k; ++t) out[static_cast<size_t>(i * k + t)] = column[t];
    }
  });
  return out;
}
}  // namespace

std::vector<std::pair<int, int>> MatchDescriptors(const cv::Mat& a, const cv::Mat& b, double ratio, bool cross_check,
                                                  bool bfloat16) {
  std::vector<std::pair<int, int>> out;
  if (a.rows < 1 || b.rows < 2 || a.cols != b.cols || a.type() != b.type()) return out;
  if (!a.isContinuous() || !b.isContinuous()) return MatchDescriptors(a.clone(), b.clone(), ratio, cross_check, bfloat16);
  std::vector<int> best_b(a.rows, -1), best_a(b.rows, -1);
  std::vector<char> passes(a.rows, 0);
  if (a.type() == CV_32F) {
    // |x - y|^2 = 2 - 2 x.y for unit vectors: the nearest is the largest dot product. In blocks of
    // rows, so that the score matrix stays small, on the matrix-product library LibTorch uses. In
    // bfloat16 the products only choose each row's candidates (4): their dot products in float32
    // decide the ratio test.
    torch::NoGradGuard no_grad;
    const torch::Tensor tb = torch::from_blob(const_cast<float*>(b.ptr<float>()), {b.rows, b.cols}, torch::kFloat32);
    const torch::Tensor tb_t = bfloat16 ? tb.to(torch::kBFloat16).t() : tb.t();
    const int block = 2048, candidates = std::min<int>(bfloat16 ? 4 : 2, b.rows);
    const auto distance = [](double dot) { return std::sqrt(std::max(0.0, 2.0 - 2.0 * dot)); };
    for (int r0 = 0; r0 < a.rows; r0 += block) {
      const int n = std::min(block, a.rows - r0);
      torch::Tensor ta = torch::from_blob(const_cast<float*>(a.ptr<float>(r0)), {n, a.cols}, torch::kFloat32);
      if (bfloat16) ta = ta.to(torch::kBFloat16);
      const torch::Tensor scores = torch::mm(ta, tb_t);
      const std::vector<int> columns =
          bfloat16 ? TopColumns<c10::BFloat16>(scores, candidates) : TopColumns<float>(scores, candidates);
      for (int i = 0; i < n; ++i) {
        const float* x = a.ptr<float>(r0 + i);
        double top[2] = {-2, -2};
        int top_j = -1;
        for (int c = 0; c < candidates; ++c) {
          const int j = columns[static_cast<size_t>(i) * candidates + c];
          const float* y = b.ptr<float>(j);
          double dot = 0;
          for (int d = 0; d < a.cols; ++d) dot += static_cast<double>(x[d]) * y[d];
          if (dot > top[0]) {
            top[1] = top[0];
            top[0] = dot;
            top_j = j;
          } else if (dot > top[1]) {
            top[1] = dot;
          }
        }
        best_b[r0 + i] = top_j;
        passes[r0 + i] = distance(top[0]) < ratio * distance(top[1]);
      }
    }
    if (cross_check) {
      // The nearest row of a for each row of b that some row passing the ratio test chose: one
      // product of those rows (a few hundred) against all of a, not a maximum over every column.
      std::vector<int64_t> chosen;
      std::vector<char> seen(b.rows, 0);
      for (int i = 0; i < a.rows; ++i) {
        if (passes[i] && !seen[best_b[i]]) seen[best_b[i]] = 1, chosen.push_back(best_b[i]);
      }
      if (!chosen.empty()) {
        torch::Tensor ta = torch::from_blob(const_cast<float*>(a.ptr<float>()), {a.rows, a.cols}, torch::kFloat32);
        torch::Tensor rows = tb.index_select(0, torch::tensor(chosen, torch::kInt64));
        if (bfloat16) ta = ta.to(torch::kBFloat16), rows = rows.to(torch::kBFloat16);
        const torch::Tensor arg = std::get<1>(torch::mm(rows, ta.t()).max(1)).contiguous();
        const auto arg_a = arg.accessor<int64_t, 1>();
        for (size_t k = 0; k < chosen.size(); ++k) best_a[chosen[k]] = static_cast<int>(arg_a[k]);
      }
    }
  } else {
    std::vector<std::vector<cv::DMatch>> knn;
    cv::BFMatcher(cv::NORM_HAMMING).knnMatch(a, b, knn, 2);
    for (const auto& k : knn) {
      if (k.size() < 2) continue;
      best_b[k[0].queryIdx] = k[0].trainIdx;
      passes[k[0].queryIdx] = k[0].distance < ratio * k[1].distance;
    }
    if (cross_check) {
      std::vector<cv::DMatch> back;
      cv::BFMatcher(cv::NORM_HAMMING).match(b, a, back);
      for (const cv::DMatch& m : back) best_a[m.queryIdx] = m.trainIdx;
    }
  }
  for (int i = 0; i < a.rows; ++i) {
    if (!passes[i] || best_b[i] < 0) continue;
    if (cross_check && best_a[best_b[i]] != i) continue;
    out.emplace_back(i, best_b[i]);
  }
  return out;
}

FeaturePairs SeedsOf(const FeaturePairs& m, double max_error, int min_seeds, double max_turn_spread_deg) {
  FeaturePairs out;
  if (m.size() < 8 || static_cast<int>(m.size()) < min_seeds) return out;
  // The turns between the two keypoints of the matches, and the densest window of them (Lowe's
  // orientation consistency): right matches share the pair's turn, give or take the viewpoint's
  // distortion; wrong ones scatter. The fundamental matrix is fitted to the matches inside, where
  // right ones are a share large enough for RANSAC's trials to find them.
  const size_t n = m.size();
  std::vector<double> turn(n);
  for (size_t k = 0; k < n; ++k) turn[k] = m.angle_b[k] - m.angle_a[k];
  const auto apart = [](double u, double v) { return std::abs(std::remainder(u - v, 360.0)); };
  size_t centre = 0, most = 0;
  for (size_t k = 0; k < n; ++k) {
    size_t count = 0;
    for (size_t l = 0; l < n; ++l) count += apart(turn[k], turn[l]) <= max_turn_spread_deg ? 1 : 0;
    if (count > most) most = count, centre = k;
  }
  std::vector<size_t> kept;
  std::vector<cv::Point2f> pa, pb;
  for (size_t k = 0; k < n; ++k) {
    if (apart(turn[k], turn[centre]) > max_turn_spread_deg) continue;
    kept.push_back(k);
    pa.push_back(m.a[k]);
    pb.push_back(m.b[k]);
  }
  if (kept.size() < 8 || static_cast<int>(kept.size()) < min_seeds) return out;
  std::vector<uchar> mask;
  const cv::Mat f = cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, max_error, 0.999, 10000, mask);
  if (f.empty() || cv::countNonZero(mask) < min_seeds) return out;
  for (size_t i = 0; i < kept.size(); ++i) {
    const size_t k = kept[i];
    if (mask[i]) out.Add(m.a[k], m.b[k], m.size_a[k], m.size_b[k], m.angle_a[k], m.angle_b[k]);
  }
  return out;
}

namespace {

// The scale of a predicted match's maps: the original resolution up to
// kMaxPredictedSide px on the longer side (a 24-megapixel pair's full-size
// maps would hold ~700 MB), reduced beyond.
constexpr int kMaxPredictedSide = 2048;
double PredictedScale(const cv::Size& size) {
  return std::min(1.0, static_cast<double>(kMaxPredictedSide) / std::max(size.width, size.height));
}
cv::Size Scaled(const cv::Size& size, double s) {
  return {std::max(1, static_cast<int>(std::lround(size.width * s))), std::max(1, static_cast<int>(std::lround(size.height * s)))};
}

// One direction of a predicted match, src -> dst: discs in src (original
// pixels) around each point, of radius[k], the flow of its local linear map
// (dst_k + maps[k] (p - src_k)). The flow reaches `margin` px beyond the
// disc (where the certainty is 0), so that the look-up's Jacobian by central
// differences sees the same map at its rim. Overlapping discs: the nearest
// point's map. The maps are `flow` and `certainty`'s size, the source
// reduced by s_src (1: original pixels), the flow in the target's pixels
// reduced by s_dst, as FlowField reads working maps.
void FillPredicted(const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst,
                   const std::vector<cv::Matx22d>& maps, const std::vector<double>& radius, int margin,
                   const cv::Vec2d& s_src, const cv::Vec2d& s_dst, cv::Mat* flow, cv::Mat* certainty) {
  // The nearest point's distance so far per pixel.
  cv::Mat nearest(flow->size(), CV_32F, cv::Scalar(std::numeric_limits<float>::max()));
  // Bands of rows on LibTorch's threads, every point in order in each: the
  // same maps as one pass.
  at::parallel_for(0, flow->rows, 16, [&](int64_t band_begin, int64_t band_end) {
    for (size_t k = 0; k < src.size(); ++k) {
      const cv::Matx22d& m = maps[k];
      const double reach = radius[k] + margin;
      // Pixels surely beyond the reach skip the square root (the margin
      // covers its rounding).
      const double beyond2 = reach * reach * (1 + 1e-9);
      // Map pixel u is original pixel (u + 0.5) / s - 0.5.
      const auto lo = [&](double v, double s, int n) { return std::clamp(static_cast<int>(std::floor((v - reach + 0.5) * s - 0.5)), 0, n - 1); };
      const auto hi = [&](double v, double s, int n) { return std::clamp(static_cast<int>(std::ceil((v + reach + 0.5) * s - 0.5)), 0, n - 1); };
      const int x0 = lo(src[k].x, s_src[0], flow->cols), x1 = hi(src[k].x, s_src[0], flow->cols);
      const int y0 = std::max<int>(lo(src[k].y, s_src[1], flow->rows), static_cast<int>(band_begin));
      const int y1 = std::min<int>(hi(src[k].y, s_src[1], flow->rows), static_cast<int>(band_end) - 1);
      for (int v = y0; v <= y1; ++v) {
        auto* f = flow->ptr<cv::Vec2f>(v);
        float* w = certainty->ptr<float>(v);
        float* near = nearest.ptr<float>(v);
        const double y = (v + 0.5) / s_src[1] - 0.5;
        const double dy = y - src[k].y, dy2 = dy * dy;
        if (dy2 > beyond2) continue;
        for (int u = x0; u <= x1; ++u) {
          const double x = (u + 0.5) / s_src[0] - 0.5;
          const double dx = x - src[k].x, d2 = dx * dx + dy2;
          if (d2 > beyond2) continue;
          const double d = std::sqrt(d2);
          if (d > reach || d >= near[u]) continue;
          near[u] = static_cast<float>(d);
          const double qx = dst[k].x + m(0, 0) * dx + m(0, 1) * dy, qy = dst[k].y + m(1, 0) * dx + m(1, 1) * dy;
          f[u] = {static_cast<float>((qx + 0.5) * s_dst[0] - 0.5 - u), static_cast<float>((qy + 0.5) * s_dst[1] - 0.5 - v)};
          w[u] = d <= radius[k] ? 1.0f : 0.0f;
        }
      }
    }
  });
}

// One direction's maps of a predicted match: the full-resolution ones or the
// working ones, whichever it holds (`full`).
struct PredictedMaps {
  cv::Mat *flow, *certainty;
};
PredictedMaps MapsOf(DenseMatch* m, bool ab, bool full) {
  if (ab) return full ? PredictedMaps{&m->flow_ab, &m->certainty_ab} : PredictedMaps{&m->work_flow_ab, &m->work_certainty_ab};
  return full ? PredictedMaps{&m->flow_ba, &m->certainty_ba} : PredictedMaps{&m->work_flow_ba, &m->work_certainty_ba};
}

// A dense match of both directions for A and B, certainty 0 everywhere: at
// the original resolution, or as working maps where PredictedScale reduces.
DenseMatch EmptyMatch(const cv::Size& size_a, const cv::Size& size_b) {
  DenseMatch m;
  m.size_a = size_a;
  m.size_b = size_b;
  const double sa = PredictedScale(size_a), sb = PredictedScale(size_b);
  const bool full = sa == 1.0 && sb == 1.0;
  m.work_a = Scaled(size_a, sa);
  m.work_b = Scaled(size_b, sb);
  for (const bool ab : {true, false}) {
    const PredictedMaps maps = MapsOf(&m, ab, full);
    const cv::Size size = ab ? m.work_a : m.work_b;
    *maps.flow = cv::Mat(size, CV_32FC2, cv::Scalar(0, 0));
    *maps.certainty = cv::Mat(size, CV_32F, cv::Scalar(0));
  }
  return m;
}

// One direction's points (src -> dst), their local maps and disc radii.
struct Predictions {
  std::vector<cv::Point2f> src, dst;
  std::vector<cv::Matx22d> maps;
  std::vector<double> radius;
};

// FillPredicted into both directions' maps of `m` (made by EmptyMatch), at
// the scales FlowField reads them with.
void FillBoth(DenseMatch* m, const Predictions& ab, const Predictions& ba, int margin) {
  const bool full = !m->flow_ab.empty();
  const auto scale = [&](const cv::Size& work, const cv::Size& size) {
    return full ? cv::Vec2d(1, 1)
                : cv::Vec2d(static_cast<double>(work.width) / size.width, static_cast<double>(work.height) / size.height);
  };
  const cv::Vec2d sa = scale(m->work_a, m->size_a), sb = scale(m->work_b, m->size_b);
  const PredictedMaps to_b = MapsOf(m, true, full), to_a = MapsOf(m, false, full);
  FillPredicted(ab.src, ab.dst, ab.maps, ab.radius, margin, sa, sb, to_b.flow, to_b.certainty);
  FillPredicted(ba.src, ba.dst, ba.maps, ba.radius, margin, sb, sa, to_a.flow, to_a.certainty);
}

}  // namespace

DenseMatch SeededMatch(const FeaturePairs& seeds, const cv::Size& size_a, const cv::Size& size_b,
                       double radius_factor) {
  DenseMatch m = EmptyMatch(size_a, size_b);
  // Keypoint angles are those of image directions (x right, y down): B turns by their difference.
  const auto similarities = [&](const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst,
                                const std::vector<float>& size_src, const std::vector<float>& size_dst,
                                const std::vector<float>& angle_src, const std::vector<float>& angle_dst) {
    Predictions p{src, dst, {}, {}};
    for (size_t k = 0; k < src.size(); ++k) {
      const double turn = (angle_dst[k] - angle_src[k]) * CV_PI / 180;
      const double scale = size_dst[k] / std::max(size_src[k], 1e-3f);
      const double c = scale * std::cos(turn), s = scale * std::sin(turn);
      p.maps.push_back({c, -s, s, c});
      p.radius.push_back(std::clamp(radius_factor * size_src[k], 16.0, 48.0));
    }
    return p;
  };
  FillBoth(&m, similarities(seeds.a, seeds.b, seeds.size_a, seeds.size_b, seeds.angle_a, seeds.angle_b),
           similarities(seeds.b, seeds.a, seeds.size_b, seeds.size_a, seeds.angle_b, seeds.angle_a), 16);
  return m;
}

DenseMatch GrownMatch(const std::vector<Correspondence>& matches, const cv::Size& size_a, const cv::Size& size_b,
                      double radius, double neighbour_radius, int min_neighbours) {
  DenseMatch m = EmptyMatch(size_a, size_b);
  std::vector<cv::Point2f> pa, pb;
  for (const Correspondence& c : matches) {
    pa.emplace_back(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
    pb.emplace_back(FromColmapPixel(c.x2), FromColmapPixel(c.y2));
  }
  // Each match with its neighbours' local affine map.
  const auto fitted = [&](const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst) {
    std::vector<std::pair<cv::Point2f, cv::Point2f>> known;
    for (size_t k = 0; k < src.size(); ++k) known.push_back({src[k], dst[k]});
    const LocalAffineField field(std::move(known), neighbour_radius);
    Predictions p;
    for (size_t k = 0; k < src.size(); ++k) {
      cv::Matx22f j;
      if (!field.At(src[k].x, src[k].y, min_neighbours, &j)) continue;
      p.src.push_back(src[k]);
      p.dst.push_back(dst[k]);
      p.maps.emplace_back(j(0, 0), j(0, 1), j(1, 0), j(1, 1));
      p.radius.push_back(radius);
    }
    return p;
  };
  FillBoth(&m, fitted(pa, pb), fitted(pb, pa), 16);
  return m;
}

}  // namespace rgm
