#include "matcher/alignment.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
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
namespace rgm {

const ChoiceTable<AlignmentFeatures>& AlignmentFeaturesChoices() {
  static const ChoiceTable<AlignmentFeatures> table = {{"none", AlignmentFeatures::kNone},
                                                       {"sift", AlignmentFeatures::kSift},
                                                       {"orb", AlignmentFeatures::kOrb},
                                                       {"akaze", AlignmentFeatures::kAkaze}};
  return table;
}

void AlignmentOptions::Check() const {
  CheckOption(min_support >= 0, "Alignment.min_support", min_support, "must not be negative");
  CheckOption(max_features >= 8, "Alignment.max_features", max_features, "must be at least 8");
  CheckOption(feature_image_size >= 64, "Alignment.feature_image_size", feature_image_size, "must be at least 64");
  CheckOption(min_inliers >= 4, "Alignment.min_inliers", min_inliers, "must be at least 4");
  CheckOption(max_hypotheses >= 1, "Alignment.max_hypotheses", max_hypotheses, "must be at least 1");
  CheckOption(min_scale_change >= 1, "Alignment.min_scale_change", min_scale_change, "must be at least 1");
  CheckOption(min_rotation_deg >= 0, "Alignment.min_rotation_deg", min_rotation_deg, "must not be negative");
  CheckOption(sift_contrast_threshold > 0, "Alignment.sift_contrast_threshold", sift_contrast_threshold,
              "must be positive");
  CheckOption(min_seeds == 0 || min_seeds >= 8, "Alignment.min_seeds", min_seeds, "must be 0 (no seeds) or at least 8");
  CheckOption(seed_radius > 0, "Alignment.seed_radius", seed_radius, "must be positive");
  CheckOption(search_scales >= 0 && search_scales <= 8, "Alignment.search_scales", search_scales, "must be in [0, 8]");
  CheckOption(search_min_inliers >= 3, "Alignment.search_min_inliers", search_min_inliers, "must be at least 3");
  CheckOption(grow_rounds >= 0, "Alignment.grow_rounds", grow_rounds, "must not be negative");
  CheckOption(grow_radius > 0, "Alignment.grow_radius", grow_radius, "must be positive");
  CheckOption(seed_max_turn_spread > 0 && seed_max_turn_spread <= 180, "Alignment.seed_max_turn_spread",
              seed_max_turn_spread, "must be in (0, 180]");
  RGM_CHECK(support_max_error > 0 && ratio > 0 && ratio <= 1 && ransac_error > 0 && max_scale > 1)
      << "AlignmentOptions: support_max_error, ratio, ransac_error or max_scale out of range";  // not flags
}


using alignment_internal::LocalScale;
using alignment_internal::LocalRotationDeg;
using alignment_internal::Plausible;
using alignment_internal::FitHomography;


namespace {

// Matches of the anchors a pair does not use yet, found in `predicted`; they
// are appended to *matches (an anchor of either image in one match only).
// Returns how many.
int AddUnused(const DenseMatch& predicted, const AnchorPoints& anchors_a, const AnchorPoints& anchors_b,
              const RefinementImage& image_a, const RefinementImage& image_b, const AnchorOptions& anchors,
              const RefinementOptions& refinement, std::vector<Correspondence>* matches) {
  AnchorOptions o = anchors;
  o.min_certainty = 0.5;  // the discs (certainty 1), nothing outside them (0)
  o.keep_unsnapped = false;
  const std::vector<Correspondence> found =
      MatchAnchors(predicted, anchors_a, anchors_b, image_a, image_b, o, refinement, nullptr);
  std::unordered_set<uint64_t> used_a, used_b;
  for (const Correspondence& c : *matches) {
    used_a.insert(ExactPointKey(c.x1, c.y1));
    used_b.insert(ExactPointKey(c.x2, c.y2));
  }
  int added = 0;
  for (const Correspondence& c : found) {
    if (!used_a.insert(ExactPointKey(c.x1, c.y1)).second) continue;
    if (!used_b.insert(ExactPointKey(c.x2, c.y2)).second) continue;
    matches->push_back(c);
    ++added;
  }
  return added;
}

}  // namespace

PairAligner::PairAligner(const AlignmentOptions& options)
    : options_(options), features_(kFeaturesCacheBytes, [](const Features& f) {
        return static_cast<int64_t>(f.points.size() * sizeof(cv::Point2f) + f.descriptors.total() * f.descriptors.elemSize());
      }),
      search_views_(int64_t{256} << 20, [](const SearchViews& v) {
        int64_t bytes = 0;
        for (const auto* maps : {&v.turned, &v.reduced}) {
          for (const SearchMap& m : *maps) {
            bytes += m.descriptors.numel() * 4 + static_cast<int64_t>(m.points.size() * sizeof(cv::Point2f));
          }
        }
        return bytes;
      }) {
  options_.Check();
}

FeaturePairs PairAligner::FeaturePairsOf(const ImageView& a, const ImageView& b) {
  FeaturePairs out;
  if (options_.features == AlignmentFeatures::kNone) return out;
  ProfileScope scope("./feature matches");
  const auto fa = FeaturesOf(a), fb = FeaturesOf(b);
  for (const auto& [i, j] : MatchDescriptors(fa->descriptors, fb->descriptors, options_.ratio, options_.cross_check, bfloat16_)) {
    out.Add(fa->points[i], fb->points[j], fa->sizes[i], fb->sizes[j], fa->angles[i], fb->angles[j]);
  }
  return out;
}

std::vector<AlignmentHypothesis> PairAligner::Hypotheses(const ImageView& a, const ImageView& b,
                                                         const std::vector<Correspondence>& matches) {
  return Hypotheses(a, b, matches, FeaturePairsOf(a, b));
}

std::vector<AlignmentHypothesis> PairAligner::Hypotheses(const ImageView& a, const ImageView& b,
                                                         const std::vector<Correspondence>& matches,
                                                         const FeaturePairs& features) {
  ProfileScope scope("./hypotheses");
  const cv::Size size_a = a.pixels.size(), size_b = b.pixels.size();
  const double threshold = options_.ransac_error * std::max(size_a.width, size_a.height);
  std::vector<AlignmentHypothesis> all;
  if (options_.from_matches) {
    std::vector<cv::Point2f> pa, pb;
    for (const Correspondence& c : matches) {
      pa.emplace_back(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
      pb.emplace_back(FromColmapPixel(c.x2), FromColmapPixel(c.y2));
    }
    all.push_back(FitHomography(pa, pb, threshold, "matches"));
  }
  if (options_.features != AlignmentFeatures::kNone) {
    all.push_back(FitHomography(features.a, features.b, threshold, ChoiceName(AlignmentFeaturesChoices(), options_.features)));
  }
  std::vector<AlignmentHypothesis> kept;
  for (AlignmentHypothesis& h : all) {
    if (h.inliers >= options_.min_inliers && Gate(size_a, size_b, &h)) kept.push_back(h);
  }
  std::stable_sort(kept.begin(), kept.end(), [](const auto& u, const auto& v) { return u.inliers > v.inliers; });
  if (static_cast<int>(kept.size()) > options_.max_hypotheses) kept.resize(options_.max_hypotheses);
  return kept;
}

bool PairAligner::Gate(const cv::Size& size_a, const cv::Size& size_b, AlignmentHypothesis* h) const {
  if (!Plausible(h->a_from_b, size_a, size_b, options_.max_scale)) return false;
  // Where the two images see the same thing: the inliers' mean (a
  // foreshortened pair's overlap polygon reaches far beyond them, to where
  // the homography's scale is another), as the network saw the pair: both
  // images at one longer side.
  h->scale = LocalScale(h->a_from_b, h->centre_b) * std::max(size_b.width, size_b.height) /
             std::max(size_a.width, size_a.height);
  h->rotation_deg = LocalRotationDeg(h->a_from_b, h->centre_b);
  const bool in_range = std::max(h->scale, 1.0 / h->scale) < options_.min_scale_change &&
                        std::abs(h->rotation_deg) < options_.min_rotation_deg;
  return !in_range;
}

DenseMatch PairAligner::MatchAligned(DenseMatcherInterface& matcher, const ImageView& a, const ImageView& b,
                                     const AlignmentHypothesis& h) {
  const AlignedCanvas canvas = MakeAlignedCanvas(a.pixels.size(), b.pixels.size(), h.a_from_b, matcher.WorkingMaxSide());
  // Unnamed: the canvases are new pixels, kept out of the matcher's per-image caches.
  ImageView ca, cb;
  {
    ProfileScope scope("./render");
    ca.pixels = RenderOnCanvas(a.pixels, canvas.canvas_from_a, canvas.size);
    cb.pixels = RenderOnCanvas(b.pixels, canvas.canvas_from_b, canvas.size);
  }
  DenseMatch inner;
  {
    ProfileScope scope("./network");
    inner = matcher.Match(ca, cb);
  }
  const bool full = !inner.flow_ab.empty();
  DenseMatch out;
  out.size_a = a.pixels.size();
  out.size_b = b.pixels.size();
  out.scale_a = inner.scale_a;
  out.scale_b = inner.scale_b;
  out.canvas_from_a = canvas.canvas_from_a;
  out.canvas_from_b = canvas.canvas_from_b;
  out.canvas = std::make_shared<const DenseMatch>(std::move(inner));
  if (full) out.MakeFullResolution();  // as the matcher was asked to
  return out;
}

namespace {

// The cells of a 1/8 feature map of `canvas` (as LocalFeatures returns them,
// row-major) whose centres, mapped back by `image_from_canvas`, lie inside the
// image of `size` by at least `margin` px (the image's own pixels): their
// descriptors (unit rows) and those centres.
void KeepInside(const cv::Mat& features, const cv::Size& canvas, const cv::Matx23d& image_from_canvas,
                const cv::Size& size, double margin, std::vector<float>* kept, std::vector<cv::Point2f>* points,
                int* dims) {
  const int w = std::max(1, canvas.width / 8), h = std::max(1, canvas.height / 8);
  RGM_CHECK(features.rows == w * h) << "search features: " << features.rows << " rows for " << w << "x" << h << " cells";
  *dims = features.cols;
  for (int i = 0; i < h; ++i) {
    for (int j = 0; j < w; ++j) {
      const double cx = 8 * j + 3.5, cy = 8 * i + 3.5;
      const double x = image_from_canvas(0, 0) * cx + image_from_canvas(0, 1) * cy + image_from_canvas(0, 2);
      const double y = image_from_canvas(1, 0) * cx + image_from_canvas(1, 1) * cy + image_from_canvas(1, 2);
      if (x < margin - 0.5 || y < margin - 0.5 || x > size.width - 0.5 - margin || y > size.height - 0.5 - margin) continue;
      const float* row = features.ptr<float>(i * w + j);
      double norm = 0;
      for (int c = 0; c < features.cols; ++c) norm += static_cast<double>(row[c]) * row[c];
      if (norm <= 0) continue;
      const float inv = static_cast<float>(1.0 / std::sqrt(norm));
      for (int c = 0; c < features.cols; ++c) kept->push_back(row[c] * inv);
      points->emplace_back(static_cast<float>(x), static_cast<float>(y));
    }
  }
}

}  // namespace

std::shared_ptr<const PairAligner::SearchViews> PairAligner::SearchViewsOf(DenseMatcherInterface& matcher,
                                                                       const ImageView& image) {
  const auto make = [&] {
    ProfileScope scope("./search features");
    SearchViews views;
    const cv::Mat rgb = ToRgb8(image.pixels);
    const cv::Size size = rgb.size();
    const int max_side = matcher.WorkingMaxSide() > 0 ? matcher.WorkingMaxSide() : std::max(size.width, size.height);
    const auto map_of = [&](const cv::Mat& canvas, const cv::Matx23d& image_from_canvas, double cell, double margin) {
      SearchMap m;
      m.cell = cell;
      std::vector<float> kept;
      int dims = 0;
      KeepInside(matcher.LocalFeatures({"", canvas}), canvas.size(), image_from_canvas, size, margin, &kept, &m.points,
                 &dims);
      m.descriptors = torch::from_blob(kept.data(), {static_cast<int64_t>(m.points.size()), dims}, torch::kFloat32).clone();
      return m;
    };
    // A view: the image turned by k * 45 degrees about its centre and scaled
    // to 1 / `reduction` of the size at which, so turned, it fills a canvas
    // of longer side max_side (the matcher's working size, so that it sees
    // the canvas as it is), in that canvas's corner; the rest of the canvas
    // filled by reflection and its cells, like those of a turned image's
    // corners, left out.
    const auto view = [&](int k, double reduction) {
      const double t = k * M_PI / 4, c = std::abs(std::cos(t)), sn = std::abs(std::sin(t));
      const double bw = c * size.width + sn * size.height, bh = sn * size.width + c * size.height;
      const double fill = static_cast<double>(max_side) / std::max(bw, bh), s = fill / reduction;
      const auto side = [](double v) { return std::max(8, static_cast<int>(std::lround(v))); };
      const cv::Size canvas(side(bw * fill), side(bh * fill)), box(side(bw * s), side(bh * s));
      cv::Mat small;
      cv::resize(rgb, small, cv::Size(side(size.width * s), side(size.height * s)), 0, 0, cv::INTER_AREA);
      const double sx = static_cast<double>(small.cols) / size.width, sy = static_cast<double>(small.rows) / size.height;
      // box_from_image = T(box centre) R(t) S(sx, sy) T(-image centre), pixel centres at integers.
      const double ct = std::cos(t), st = std::sin(t);
      const cv::Matx33d T1(1, 0, (box.width - 1) / 2.0, 0, 1, (box.height - 1) / 2.0, 0, 0, 1);
      const cv::Matx33d R(ct, -st, 0, st, ct, 0, 0, 0, 1);
      const cv::Matx33d S(sx, 0, 0, 0, sy, 0, 0, 0, 1);
      const cv::Matx33d T0(1, 0, -(size.width - 1) / 2.0, 0, 1, -(size.height - 1) / 2.0, 0, 0, 1);
      const cv::Matx33d box_from_image = T1 * R * S * T0;
      const cv::Matx33d image_from_small(1 / sx, 0, 0.5 / sx - 0.5, 0, 1 / sy, 0.5 / sy - 0.5, 0, 0, 1);
      cv::Mat turned, full;
      if (k == 0) {
        turned = small;
      } else {
        cv::warpAffine(small, turned, cv::Mat(cv::Matx23d((box_from_image * image_from_small).val)), box,
                       cv::INTER_LINEAR, cv::BORDER_REFLECT_101);
      }
      cv::copyMakeBorder(turned, full, 0, std::max(0, canvas.height - turned.rows), 0,
                         std::max(0, canvas.width - turned.cols), cv::BORDER_REFLECT_101);
      const cv::Matx33d image_from_box = box_from_image.inv();
      return map_of(full, cv::Matx23d(image_from_box.val), 8 / s, k % 2 == 0 ? 0.0 : 4 / s);
    };
    // The turned views one sqrt(2) step below the working size, the reduced
    // ones below that: every turn meets every scale change up to
    // sqrt(2)^search_scales either way.
    for (int k = 0; k < 8; ++k) views.turned.push_back(view(k, std::sqrt(2.0)));
    for (int k = 1; k <= options_.search_scales; ++k) views.reduced.push_back(view(0, std::pow(std::sqrt(2.0), k + 1)));
    return views;
  };
  if (image.name.empty()) return std::make_shared<const SearchViews>(make());
  std::ostringstream key;
  key << image.name << '\n' << image.pixels.cols << 'x' << image.pixels.rows << '\n' << matcher.Fingerprint();
  return search_views_.Get(key.str(), make);
}

AlignmentHypothesis PairAligner::SearchHypothesis(DenseMatcherInterface& matcher, const ImageView& a,
                                                  const ImageView& b) {
  const auto va = SearchViewsOf(matcher, a), vb = SearchViewsOf(matcher, b);
  ProfileScope scope("./search");
  AlignmentHypothesis best;
  best.source = "search";
  // Mutual nearest neighbours of `big`'s cells and each map of `small`'s,
  // then one similarity B -> A per map.
  const auto score = [&](const SearchMap& big, const std::vector<const SearchMap*>& small, bool big_is_a) {
    if (big.points.size() < 8) return;
    torch::Tensor lhs = big.descriptors;
    std::vector<torch::Tensor> parts;
    for (const SearchMap* m : small) parts.push_back(m->descriptors);
    torch::Tensor rhs = torch::cat(parts, 0);
    if (bfloat16_) lhs = lhs.to(torch::kBFloat16), rhs = rhs.to(torch::kBFloat16);
    const torch::Tensor sims = torch::mm(lhs, rhs.t()).to(torch::kFloat32);  // [rows, all small cells]
    int64_t offset = 0;
    for (const SearchMap* m : small) {
      const int64_t n = static_cast<int64_t>(m->points.size());
      if (n < 8) {
        offset += n;
        continue;
      }
      const torch::Tensor block = sims.slice(1, offset, offset + n);
      const torch::Tensor best_col = std::get<1>(block.max(1)).contiguous();  // per big row
      const torch::Tensor best_row = std::get<1>(block.max(0)).contiguous();  // per small cell
      const int64_t* bc = best_col.data_ptr<int64_t>();
      const int64_t* br = best_row.data_ptr<int64_t>();
      std::vector<cv::Point2f> pa, pb;
      for (int64_t c = 0; c < n; ++c) {
        const int64_t r = br[c];
        if (bc[r] != c) continue;
        const cv::Point2f& pbig = big.points[r];
        const cv::Point2f& psmall = m->points[c];
        pa.push_back(big_is_a ? pbig : psmall);
        pb.push_back(big_is_a ? psmall : pbig);
      }
      offset += n;
      if (static_cast<int>(pa.size()) < options_.search_min_inliers) continue;
      const double cell_a = big_is_a ? big.cell : m->cell;
      std::vector<uchar> inlier;
      const cv::Mat affine = cv::estimateAffinePartial2D(pb, pa, inlier, cv::RANSAC, 1.5 * cell_a, 2000, 0.999, 10);
      if (affine.empty()) continue;
      const int count = cv::countNonZero(inlier);
      if (count <= best.inliers) continue;
      best.inliers = count;
      best.a_from_b = cv::Matx33d(affine.at<double>(0, 0), affine.at<double>(0, 1), affine.at<double>(0, 2),
                                  affine.at<double>(1, 0), affine.at<double>(1, 1), affine.at<double>(1, 2), 0, 0, 1);
      cv::Point2d centre(0, 0);
      for (size_t k = 0; k < inlier.size(); ++k) {
        if (inlier[k]) centre += cv::Point2d(pb[k]);
      }
      best.centre_b = centre / count;
    }
  };
  std::vector<const SearchMap*> reduced_a, reduced_b;
  for (const SearchMap& m : va->reduced) reduced_a.push_back(&m);
  for (const SearchMap& m : vb->reduced) reduced_b.push_back(&m);
  for (int k = 0; k < 8; ++k) {
    // B's content smaller in A (A zoomed in: A reduced) against B turned; B
    // zoomed in against A turned; and the turn alone (not k = 0: the first pass).
    score(vb->turned[k], reduced_a, false);
    score(va->turned[k], reduced_b, true);
    if (k > 0) score(va->turned[k], {&vb->turned[0]}, true);
  }
  if (best.inliers < options_.search_min_inliers) best.inliers = 0;
  return best;
}

std::string AlignmentOptions::Fingerprint() const {
  const AlignmentOptions& o = *this;
  if (!o.enabled) return "align=0";
  std::ostringstream out;
  out << "align=1 sup=" << o.min_support << "/" << o.support_max_error << " from_matches=" << o.from_matches
      << " feat=" << ChoiceName(AlignmentFeaturesChoices(), o.features) << "/" << o.max_features << "/"
      << o.feature_image_size << "/" << o.ratio << "/" << o.sift_contrast_threshold << "/root/" << o.cross_check
      << " seeds=" << o.min_seeds << "/" << o.seed_radius << "/" << o.seed_max_turn_spread << " grow=" << o.grow_rounds << "/" << o.grow_radius << " inl=" << o.min_inliers << " ransac=" << o.ransac_error
      << " hyp=" << o.max_hypotheses << " scale=" << o.max_scale << " change=" << o.min_scale_change << "/"
      << o.min_rotation_deg;
  if (o.search) out << " search=" << o.search_scales << "/" << o.search_min_inliers;
  return out.str();
}

std::string PairAligner::Fingerprint() const { return options_.Fingerprint(); }

AlignedPairResult AlignWeakPair(DenseMatcherInterface& matcher, PairAligner& aligner, const ImageView& a,
                                const ImageView& b, std::vector<Correspondence> matches,
                                const AnchorPoints& anchors_a, const AnchorPoints& anchors_b,
                                const RefinementImage& image_a, const RefinementImage& image_b,
                                const AnchorOptions& anchors, const RefinementOptions& first_pass_refinement,
                                int first_support) {
  AlignedPairResult r;
  // No give-up at the coarse level here: a seed predicted through a feature
  // match's similarity, or a look-up on a canvas of a large scale change,
  // may be 10 px off and still travelling there (matcher/refinement.h).
  RefinementOptions refinement = first_pass_refinement;
  refinement.coarse_give_up_ncc = 0;
  const AlignmentOptions& o = aligner.options();
  r.first_support = r.support = first_support >= 0 ? first_support : GeometricSupport(matches, o.support_max_error);
  r.matches = std::move(matches);
  if (r.first_support >= o.min_support) return r;
  r.weak = true;
  AnchorOptions scaled = anchors;
  scaled.scaled_snap = true;
  // A hypothesis matched on its canvas and looked up at the anchors; its
  // matches replace the kept ones (and whatever seeded them) when they have
  // more support.
  const auto try_hypothesis = [&](const AlignmentHypothesis& h) {
    const DenseMatch aligned = aligner.MatchAligned(matcher, a, b, h);
    AnchorMatchStats stats;
    auto found = MatchAnchors(aligned, anchors_a, anchors_b, image_a, image_b, scaled, refinement, &stats);
    const int support = GeometricSupport(found, o.support_max_error);
    if (support <= r.support) return;
    r.matches = std::move(found);
    r.stats = stats;
    r.support = support;
    r.aligned_by = h.source;
    r.aligned_inliers = h.inliers;
    r.seeded = r.grown = 0;
  };
  const FeaturePairs features = aligner.FeaturePairsOf(a, b);
  for (const AlignmentHypothesis& h : aligner.Hypotheses(a, b, r.matches, features)) try_hypothesis(h);
  // Still weak: the anchors around the feature seeds, united with the kept matches (an anchor of
  // either image in one match only, the kept ones first).
  const auto seed = [&] {
    const FeaturePairs seeds = SeedsOf(features, o.support_max_error, o.min_seeds, o.seed_max_turn_spread);
    r.seeds = static_cast<int>(seeds.size());
    if (seeds.size() == 0) return;
    std::vector<Correspondence> united = r.matches;
    {
      ProfileScope scope("./seeds");
      AddUnused(SeededMatch(seeds, a.pixels.size(), b.pixels.size(), o.seed_radius), anchors_a, anchors_b, image_a,
                image_b, scaled, refinement, &united);
    }
    {  // which seeds produced the added matches (the nearest seed in A)
      std::vector<char> productive(seeds.size(), 0);
      for (size_t k = r.matches.size(); k < united.size(); ++k) {
        size_t best = 0;
        double best_d = 1e30;
        for (size_t s = 0; s < seeds.size(); ++s) {
          const double d = std::hypot(FromColmapPixel(united[k].x1) - seeds.a[s].x, FromColmapPixel(united[k].y1) - seeds.a[s].y);
          if (d < best_d) best_d = d, best = s;
        }
        productive[best] = 1;
      }
      r.productive_seeds = static_cast<int>(std::count(productive.begin(), productive.end(), 1));
    }
    // Grown: the anchors around the pair's matches, predicted by the local affine maps of their
    // neighbours, in rounds while they add matches.
    const size_t seeded = united.size();
    for (int round = 0; round < o.grow_rounds && united.size() > r.matches.size(); ++round) {
      ProfileScope scope("./growth");
      if (AddUnused(GrownMatch(united, a.pixels.size(), b.pixels.size(), o.grow_radius, 3 * o.grow_radius, 4), anchors_a,
                    anchors_b, image_a, image_b, scaled, refinement, &united) == 0) {
        break;
      }
    }
    const int support = GeometricSupport(united, o.support_max_error);
    if (support <= r.support) return;
    r.seeded = static_cast<int>(united.size() - r.matches.size());
    r.grown = static_cast<int>(united.size() - seeded);
    r.matches = std::move(united);
    r.support = support;
    r.aligned_by = r.aligned_by.empty() ? "seeds" : r.aligned_by + " + seeds";
  };
  if (r.support < o.min_support && o.min_seeds > 0) seed();
  // Still weak: the coarse search over turns and scales, its hypothesis matched as the others are.
  if (r.support < o.min_support && o.search && matcher.MatchesAnyImage()) {
    r.searched = true;
    AlignmentHypothesis h = aligner.SearchHypothesis(matcher, a, b);
    r.search_inliers = h.inliers;
    if (h.inliers > 0 && aligner.Gate(a.pixels.size(), b.pixels.size(), &h)) try_hypothesis(h);
  }
  return r;
}

}  // namespace rgm
