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
//     detected once per image and matched per pair with Lowe's ratio test.
// The best hypothesis renders both images on one canvas: the frame of the
// image whose content is larger (the zoomed-in one), cropped to the overlap,
// the other image warped into it and so magnified, never shrunk onto a black
// border. The network matches the canvas pair; its flows are composed back
// through the two warps (DenseMatch::canvas), so every caller sees flows in
// the original images' pixels and refines them at full resolution as usual.
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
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
  int max_features = 3000;          // features per image
  int feature_image_size = 1024;    // longer side at which features are detected (larger images are reduced)
  double ratio = 0.8;               // Lowe's ratio test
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

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing; the
  // functions that take the options call it again.
  void Check() const;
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

class PairAligner {
 public:
  explicit PairAligner(const AlignmentOptions& options);
  const AlignmentOptions& options() const { return options_; }
  // Hypotheses for A and B, most inliers first, those under min_inliers or
  // degenerate dropped; `matches` are the pair's refined matches so far
  // (COLMAP pixels), the source of the "matches" hypothesis.
  std::vector<AlignmentHypothesis> Hypotheses(const ImageView& a, const ImageView& b,
                                              const std::vector<Correspondence>& matches);
  // The pair matched on the canvas of `h` by `matcher` (at its working size);
  // flows composed back to the original images' pixels.
  DenseMatch MatchAligned(DenseMatcherInterface& matcher, const ImageView& a, const ImageView& b,
                          const AlignmentHypothesis& h);
  // What changes results, for caches and logs.
  std::string Fingerprint() const;

 private:
  struct Features {
    std::vector<cv::Point2f> points;  // network pixels of the original image
    cv::Mat descriptors;
  };
  std::shared_ptr<const Features> FeaturesOf(const ImageView& image);

  AlignmentOptions options_;
  LruCache<std::string, Features> features_;
};

// A weak pair aligned as rgm match does it, after its first pass and the
// guided rounds: where `matches` (its refined matches so far) have a
// GeometricSupport under min_support, each hypothesis is matched on its
// canvas and looked up at the anchors; the aligned matches replace `matches`
// when they have more support.
struct AlignedPairResult {
  std::vector<Correspondence> matches;  // the kept ones (`matches` when no hypothesis did better)
  AnchorMatchStats stats;               // of the aligned look-up (when kept)
  int first_support = 0;                // of the given matches
  int support = 0;                      // of the kept ones
  bool weak = false;                    // hypotheses were tried
  std::string aligned_by;               // the kept hypothesis' source ("": none)
  int aligned_inliers = 0;
};
AlignedPairResult AlignWeakPair(DenseMatcherInterface& matcher, PairAligner& aligner, const ImageView& a,
                                const ImageView& b, std::vector<Correspondence> matches,
                                const AnchorPoints& anchors_a, const AnchorPoints& anchors_b,
                                const RefinementImage& image_a, const RefinementImage& image_b,
                                const AnchorOptions& anchors, const RefinementOptions& refinement);

}  // namespace rgm
