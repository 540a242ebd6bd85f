// Align, then match, then compose: wide baselines brought into the network's
// range before it looks.
//
// The network holds about 1.4x scale and 30 degrees between its two images.
// A pair beyond that (zoom, in-plane rotation, strong viewpoint change) gets a
// weak or wrong first pass, which refinement rightly rejects. For such a pair
// (GeometricSupport below a threshold), hypotheses of how B sits in A -- a
// homography B -> A -- are made cheaply and scored by their RANSAC inliers:
//   - from the pair's refined matches so far (PDC-Net+'s second stage);
//   - from scale- and rotation-invariant OpenCV features (SIFT by default),
//     detected once per image and matched per pair (Lowe's ratio test and
//     mutual nearest neighbours).
// The best hypothesis renders both images on one canvas: the frame of the
// image whose content is larger (the zoomed-in one), cropped to the overlap,
// the other image warped into it and so magnified, never shrunk onto a black
// border. The network matches the canvas pair; its flows are composed back
// through the two warps (DenseMatch::canvas), so every caller sees flows in
// the original images' pixels and refines them at full resolution as usual.
//
// A pair still weak after that (a viewpoint change on a non-planar scene: no
// homography describes it) is seeded by the same features: their matches
// consistent with one fundamental matrix each carry the local similarity of
// their two keypoints (scale ratio, turn), which predicts where the anchors
// around the keypoint land in the other image. Those anchors are refined at
// full resolution, snapped and united with the pair's matches, so the pair
// gets what SIFT sees, on the anchors its tracks share.
//
// A pair that neither the hypotheses nor the seeds made strong (no
// homography from the matches, too few feature matches: little texture SIFT
// can use) gets a coarse search: the matcher's own 1/8 features of each image
// turned in 45-degree steps and reduced in sqrt(2) steps, made once per image,
// every turn against every scale change matched cell to cell and fitted with
// one similarity; the best one is matched as a hypothesis.
#pragma once

#include <functional>

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <torch/torch.h>
#include <vector>

#include "matcher/anchors.h"
#include "matcher/dense_matcher.h"
#include "util/correspondence.h"
#include "util/lru_cache.h"
#include "util/options.h"

namespace rgm {

// Which scale- and rotation-invariant features make the feature hypothesis.
enum class AlignmentFeatures {
  kNone,   // no feature hypothesis
  kSift,   // OpenCV SIFT
  kOrb,    // OpenCV ORB (faster, fewer correct matches on zoom)
  kAkaze,  // OpenCV AKAZE
};
const ChoiceTable<AlignmentFeatures>& AlignmentFeaturesChoices();  // "none", "sift", "orb", "akaze"

struct AlignmentOptions {
  bool enabled = true;  // align and match again the pairs whose first pass is weak
  // A first pass with at least this many matches consistent with one
  // fundamental matrix (GeometricSupport) is kept as it is and pays nothing more.
  int min_support = 100;
  double support_max_error = 4.0;  // px: the fundamental matrix's RANSAC threshold (COLMAP's verification default)
  bool from_matches = true;        // a homography from the pair's refined matches so far
  AlignmentFeatures features = AlignmentFeatures::kSift;
  // Features per image and the longer side they are detected at (larger
  // images are reduced). Measured on fountain-P11 and Herz-Jesus-P25's widest
  // pairs (1536 px; truth: the ground-truth epipolar geometry): at 1024 px
  // and 3000 features 6-13 correct of 56-80 matches, too few for a right
  // relative pose; at full size 22-36 correct, poses 0.3-7 deg off.
  // 4000 at 1200 px (issue 47; BENCHMARKS.md, "Alignment's features"): the
  // thinned Herz-Jesus-P25 scenes' alignment 5.0 -> 3.0 s and 5.6 -> 3.1 s,
  // 13 of 20 and 13 of 23 weak pairs improved (14 and 13 at 8000 and 1600
  // px), every model's AUC@5 within 0.7 (higher on three of six scenes).
  int max_features = 4000;
  int feature_image_size = 1200;
  // SIFT's contrast threshold (OpenCV's, divided by its 3 layers an octave):
  // 0.02 is COLMAP's default peak threshold (0.0067); OpenCV's 0.04 keeps half
  // as many features and, on those pairs, half as many correct matches.
  double sift_contrast_threshold = 0.02;
  double ratio = 0.8;               // Lowe's ratio test (SIFT as RootSIFT, as COLMAP does)
  bool cross_check = true;          // keep mutual nearest neighbours only
  // A hypothesis needs this many homography inliers (RANSAC at
  // ransac_error x the longer side of A, in A's pixels) to be matched
  // (measured: on rgm_bench_wide's zoomed and turned pairs SIFT gives 80-660;
  // on Herz-Jesus-P25's unmatched pairs 15-25, none of which matched better aligned).
  int min_inliers = 30;
  double ransac_error = 0.008;
  int max_hypotheses = 1;  // hypotheses matched by the network, most inliers first
  double max_scale = 6.0;  // hypotheses whose scale change exceeds this (either way) are degenerate
  // A hypothesis inside the network's range (scale change under
  // min_scale_change either way and turn under min_rotation_deg, at the
  // inliers' mean in B, as the network saw the pair) is not matched: the first
  // pass already looked at the pair so (measured: on Herz-Jesus-P25 none of
  // the 36 such pairs matched better aligned; on rgm_bench_wide the pairs
  // under 1.4x and 30 deg match without alignment). 1 and 0: match every one.
  double min_scale_change = 1.4;
  double min_rotation_deg = 30.0;
  // Feature seeds: a pair still under min_support after the hypotheses gets
  // the anchors around its feature matches consistent with one fundamental
  // matrix (support_max_error), when there are at least min_seeds of them,
  // each predicting the anchors within seed_radius x its keypoint's size
  // (clamped to 16-48 px) through its similarity. 0: no seeds. Measured on
  // the thinned development scenes: the seeded pairs whose pose came out
  // right had 21-150 seeds; the one wrong (Herz-Jesus-P25 0000-0012, 40 deg
  // off; COLMAP SIFT verifies it too, 160 deg off) had 15.
  int min_seeds = 20;
  double seed_radius = 2.5;
  // Seeds turn within this many degrees of the pair's most common turn
  // (measured, 1536 px, against the ground truth: of the right matches of
  // the widest pairs 77-95 % lie within 30 deg of it, of the wrong ones 25-35 %).
  double seed_max_turn_spread = 30.0;
  // The seeded matches then grow: in up to grow_rounds rounds, the anchors
  // within grow_radius px of a match are predicted by the local affine map of
  // the matches around it (within 3x that) and refined as the seeds' are.
  int grow_rounds = 2;
  double grow_radius = 24.0;
  // Coarse search, for a pair still weak after the hypotheses and the seeds
  // (no homography from the matches or the features): the matcher's own 1/8
  // features of each image turned in 45-degree steps and reduced in sqrt(2)
  // steps, made once per image; for every turn and scale change between the
  // two, the mutual nearest neighbours of the two images' cells fitted with
  // one similarity by RANSAC (1.5 cells). The combination with the most
  // inliers, at least search_min_inliers, is matched as a hypothesis
  // ("search"), through the same range gate as the others. Off by default:
  // measured (BENCHMARKS.md), on rgm_bench_wide without the
  // feature hypothesis it takes 12 of 64 pairs to 40; with it, the same 59 of
  // 64; on the thinned development scenes it kept no pair and cost 0-27 % of
  // the run (~450 ms an image, ~190 ms a pair searched).
  bool search = false;
  int search_scales = 4;         // reductions by sqrt(2)^1 .. sqrt(2)^search_scales (4: up to 4x either way)
  int search_min_inliers = 20;   // cells

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing; the
  // functions that take the options call it again.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

// How B sits in A.
struct AlignmentHypothesis {
  cv::Matx33d a_from_b = cv::Matx33d::eye();  // homography, network pixels of B -> of A
  int inliers = 0;                           // RANSAC inliers that made it
  std::string source;                        // "matches", "sift", ...
  cv::Point2d centre_b{0, 0};                // the mean of the inliers in B (B's pixels), when there are any
  double scale = 1, rotation_deg = 0;        // at centre_b, as the network saw the pair
};

// The canvas of an aligned pair: its size and where each image's network
// pixels land on it.
struct AlignedCanvas {
  cv::Size size;
  cv::Matx33d canvas_from_a = cv::Matx33d::eye(), canvas_from_b = cv::Matx33d::eye();
  bool frame_a = true;  // the canvas is a crop of A's frame (B warped into it), else of B's
};

// The canvas for A (size_a) and B (size_b) aligned by `a_from_b`: the frame of
// the image whose content is larger, cropped to the bounding box of the
// overlap, scaled to `max_side` on its longer side.
AlignedCanvas MakeAlignedCanvas(const cv::Size& size_a, const cv::Size& size_b, const cv::Matx33d& a_from_b,
                                int max_side);

// An image resampled onto a canvas (network pixels; reduced first where the
// warp shrinks it, so nothing aliases).
cv::Mat RenderOnCanvas(const cv::Mat& image, const cv::Matx33d& canvas_from_image, const cv::Size& canvas);

// Matches consistent with one fundamental matrix (RANSAC at `max_error` px),
// what verification will roughly keep; at most 2000 matches are tested (the
// count scaled up). Fewer than 8 matches: 0.
int GeometricSupport(const std::vector<Correspondence>& matches, double max_error);

// The features of a pair matched (see AlignmentOptions): points in network
// pixels of the original images, and each keypoint's size (px) and angle
// (deg, OpenCV's) there.
struct FeaturePairs {
  std::vector<cv::Point2f> a, b;
  std::vector<float> size_a, size_b, angle_a, angle_b;
  size_t size() const { return a.size(); }
  void Add(const cv::Point2f& pa, const cv::Point2f& pb, float sa, float sb, float aa, float ab) {
    a.push_back(pa);
    b.push_back(pb);
    size_a.push_back(sa);
    size_b.push_back(sb);
    angle_a.push_back(aa);
    angle_b.push_back(ab);
  }
};

// Nearest neighbours of each row of `a` among the rows of `b` (float
// descriptors of unit length, compared by dot product in blocks; binary ones
// by Hamming distance): the pairs (i, j) that pass Lowe's ratio test on
// distances and, with cross_check, are each other's nearest. `bfloat16`: the
// products that choose each row's candidates in bfloat16 (5x faster where
// the CPU has it natively), the ratio test on their float32 products.
std::vector<std::pair<int, int>> MatchDescriptors(const cv::Mat& a, const cv::Mat& b, double ratio, bool cross_check,
                                                  bool bfloat16 = false);

// The feature matches' seeds: of those whose turn (the difference of their
// keypoints' angles) lies within max_turn_spread_deg of the most common one,
// the ones consistent with one fundamental matrix (RANSAC at max_error px);
// none when fewer than min_seeds.
FeaturePairs SeedsOf(const FeaturePairs& matches, double max_error, int min_seeds, double max_turn_spread_deg);

// A dense match that holds only what the seeds predict: within a disc
// around each seed (radius_factor x its size, 16-48 px) the flow of its
// similarity and certainty 1, elsewhere certainty 0; both directions, at
// the original resolution up to 2048 px on the longer side (working maps of
// that size beyond).
DenseMatch SeededMatch(const FeaturePairs& seeds, const cv::Size& size_a, const cv::Size& size_b,
                       double radius_factor);

// A dense match that holds only what a pair's matches (COLMAP pixels)
// predict: within `radius` px of each match, the flow of the local affine map
// fitted to the matches within `neighbour_radius` (at least min_neighbours of
// them) and certainty 1; elsewhere certainty 0. Both directions, sized as
// SeededMatch's.
DenseMatch GrownMatch(const std::vector<Correspondence>& matches, const cv::Size& size_a, const cv::Size& size_b,
                      double radius, double neighbour_radius, int min_neighbours);

class PairAligner {
 public:
  explicit PairAligner(const AlignmentOptions& options);
  const AlignmentOptions& options() const { return options_; }
  // Hypotheses for A and B, most inliers first, those under min_inliers or
  // degenerate dropped; `matches` are the pair's refined matches so far
  // (COLMAP pixels), the source of the "matches" hypothesis.
  std::vector<AlignmentHypothesis> Hypotheses(const ImageView& a, const ImageView& b,
                                              const std::vector<Correspondence>& matches);
  // The same, given the pair's feature matches (FeaturePairsOf).
  std::vector<AlignmentHypothesis> Hypotheses(const ImageView& a, const ImageView& b,
                                              const std::vector<Correspondence>& matches,
                                              const FeaturePairs& features);
  // Whether hypothesis `h` is to be matched: plausible (not folding, under
  // max_scale) and outside the network's range (min_scale_change,
  // min_rotation_deg); sets its scale and rotation at centre_b.
  bool Gate(const cv::Size& size_a, const cv::Size& size_b, AlignmentHypothesis* h) const;
  // The pair's feature matches (empty when features are off).
  FeaturePairs FeaturePairsOf(const ImageView& a, const ImageView& b);
  // One image whose features PrepareFeatures detects: its name and size (as
  // FeaturesOf keys it), its pixels and mask (called on worker threads: both
  // must be safe to call concurrently).
  struct FeatureSource {
    std::string name;
    cv::Size size;
    std::function<cv::Mat()> pixels;
    std::function<cv::Mat()> mask;  // empty function: no mask
  };
  // Detects the features of the images not kept yet, several images at once
  // (one thread each), so that the pairs after it find them kept: OpenCV's
  // SIFT keeps two cores busy on one image 1.5x, not 2x (BENCHMARKS.md).
  // The same features as FeaturesOf's, image by image.
  void PrepareFeatures(const std::vector<FeatureSource>& images);
  // The pair matched on the canvas of `h` by `matcher` (at its working size);
  // flows composed back to the original images' pixels.
  DenseMatch MatchAligned(DenseMatcherInterface& matcher, const ImageView& a, const ImageView& b,
                          const AlignmentHypothesis& h);
  // The coarse search's best hypothesis of how B sits in A (inliers 0 when
  // none has search_min_inliers; not gated by range or plausibility). Needs a
  // matcher with LocalFeatures.
  AlignmentHypothesis SearchHypothesis(DenseMatcherInterface& matcher, const ImageView& a, const ImageView& b);
  // What changes results, for caches and logs.
  std::string Fingerprint() const;
  // Feature matching in bfloat16 (MatchDescriptors): set by the caller from
  // the matcher's precision, which is part of the pair's cache key.
  void SetBfloat16(bool bfloat16) { bfloat16_ = bfloat16; }
  // The mask of an image by name (matcher/masks.h; empty: none): its ignored
  // pixels get no feature. Unset: no masks.
  void SetMasks(std::function<cv::Mat(const std::string&)> mask_of) { mask_of_ = std::move(mask_of); }

 private:
  struct Features {
    std::vector<cv::Point2f> points;  // network pixels of the original image
    std::vector<float> sizes, angles;  // there
    cv::Mat descriptors;
  };
  std::shared_ptr<const Features> FeaturesOf(const ImageView& image);
  static constexpr int64_t kFeaturesCacheBytes = int64_t{256} << 20;
  static std::string FeaturesKey(const std::string& name, const cv::Size& size);
  // An image's features (pixels as ImageView's; mask empty: none).
  Features Detect(const cv::Mat& pixels, const cv::Mat& mask) const;
  std::function<cv::Mat(const std::string&)> mask_of_;
  // One view of an image for the coarse search: the matcher's 1/8 features
  // of its cells inside the image and where the cells' centres lie in the
  // original image (network pixels).
  struct SearchMap {
    torch::Tensor descriptors;  // [N, D] float32, rows of unit length
    std::vector<cv::Point2f> points;
    double cell = 8;            // a cell's width in the original image's pixels
  };
  struct SearchViews {
    std::vector<SearchMap> turned;   // by k * 45 degrees, k = 0..7, one sqrt(2) step below the working size
    std::vector<SearchMap> reduced;  // [k - 1]: unturned, sqrt(2)^k below the turned ones, k = 1..search_scales
  };
  std::shared_ptr<const SearchViews> SearchViewsOf(DenseMatcherInterface& matcher, const ImageView& image);

  AlignmentOptions options_;
  bool bfloat16_ = false;
  LruCache<std::string, Features> features_;
  LruCache<std::string, SearchViews> search_views_;
};

// A weak pair aligned as rgm match does it, after its first pass and the
// guided rounds: where `matches` (its refined matches so far) have a
// GeometricSupport under min_support, each hypothesis is matched on its
// canvas and looked up at the anchors; the aligned matches replace `matches`
// when they have more support. A pair still under min_support then gets its
// feature seeds' matches, united with the kept ones when that adds support.
// `first_support`: the matches' GeometricSupport when the caller has it
// (-1: computed here), so that each pair's matches are checked once.
struct AlignedPairResult {
  std::vector<Correspondence> matches;  // the kept ones (`matches` when no hypothesis did better)
  AnchorMatchStats stats;               // of the aligned look-up (when a hypothesis is kept)
  int first_support = 0;                // of the given matches
  int support = 0;                      // of the kept ones
  bool weak = false;                    // hypotheses were tried
  std::string aligned_by;               // what made the kept matches: a hypothesis' source, "seeds", both ("": none)
  int aligned_inliers = 0;              // the kept hypothesis' inliers
  int seeds = 0;                        // feature seeds (when tried)
  int seeded = 0;                       // matches the seeds and their growth added (when kept)
  int grown = 0;                        // of those, by growth
  int productive_seeds = 0;             // seeds that produced at least one added match
  int search_inliers = 0;               // the coarse search's best hypothesis (when searched)
  bool searched = false;                // the coarse search ran
};
AlignedPairResult AlignWeakPair(DenseMatcherInterface& matcher, PairAligner& aligner, const ImageView& a,
                                const ImageView& b, std::vector<Correspondence> matches,
                                const AnchorPoints& anchors_a, const AnchorPoints& anchors_b,
                                const RefinementImage& image_a, const RefinementImage& image_b,
                                const AnchorOptions& anchors, const RefinementOptions& refinement,
                                int first_support = -1);

}  // namespace rgm
