// Full-resolution refinement of coarse correspondences (the network matches at
// ~576 px; one of its pixels is 2-3 original pixels).
//
// Each correspondence p (image A) -> q0 (image B) is refined by Lucas-Kanade
// at the original resolution: the window around p in A is compared with B
// sampled at q + J u, where J is the local affine map of the dense flow (its
// Jacobian, so zoom, rotation and shear between the views do not break the
// window), and only the translation q is solved for (inverse compositional
// Gauss-Newton with gain and bias normalisation, coarse to fine over a
// Gaussian pyramid). A refined match must pass three checks:
//   - the solve converged, well conditioned (structure tensor of the window);
//   - zero-normalised cross-correlation of the final windows >= min_ncc
//     (a point still under give_up_ncc after give_up_after updates at full
//     resolution stops there);
//   - the same refinement from q back to A, seeded at p, returns within
//     max_fb_error px of p (forward-backward check).
// The match's score becomes certainty x max(0, ncc).
//
// Pixel convention: network pixels (centre of pixel (i, j) at (j, i)) inside;
// the Correspondence API is in COLMAP pixels (util/correspondence.h).
#pragma once

#include <string>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <opencv2/core.hpp>
#include <unordered_map>
#include <utility>
#include <vector>

#include "matcher/local_geometry.h"
#include "util/correspondence.h"

namespace rgm {

struct RefinementOptions {
  bool enabled = true;          // refine at the original resolution
  int window = 21;              // window side in pixels (odd), at every pyramid level
  int levels = 2;               // pyramid levels (1: full resolution only)
  int max_iterations = 12;      // Gauss-Newton iterations per level
  double epsilon = 0.02;        // px: a level stops when the update is smaller
  // Level 0 gives a point up when its correlation after give_up_after updates
  // is still under give_up_ncc (not flags; give_up_after past max_iterations:
  // never). Measured on Herz-Jesus-P8's matching (BENCHMARKS.md):
  // 71 k of 321 k refinements were under 0.5 after 3 updates, 241 of them
  // ended over min_ncc; they had taken 23 updates each, a kept point 11.
  int give_up_after = 3;
  double give_up_ncc = 0.5;
  // The same at the coarser levels, lower: a seed several pixels off is
  // still travelling there (rgm_bench_refinement, P25 0003 and 0010: seeds
  // 10 px off refined 65.8 % without it, 59.4 % with it; the same 86.5 % from
  // 0.5 to 4 px). Measured on Herz-Jesus-P25's matching (every 8th
  // refinement's correlations traced, BENCHMARKS.md): 60 % of the
  // refinements that fail never converge at level 1 in max_iterations; under
  // 0.3 after 3 updates there saves 16.5 % of all the updates and loses
  // 0.20 % of the kept matches. Alignment passes 0 (AlignWeakPair).
  double coarse_give_up_ncc = 0.3;
  bool affine = true;           // warp the window by the flow's Jacobian
  double max_fb_error = 1.0;    // px: the backward refinement must land this close to p
  double min_ncc = 0.8;         // ZNCC of the final windows
  double min_eigenvalue = 4.0;  // smallest eigenvalue of the window's mean structure tensor (grey levels^2 per px^2)
  double max_shift = 12.0;      // px: refinement may move the seed at most this far
  // Matches whose refinement fails: drop them (false) or keep the seed with
  // its score times unrefined_score_factor (true).
  bool keep_unrefined = false;
  double unrefined_score_factor = 0.25;
  // MiB of prepared full-resolution images the match stage keeps for
  // refinement (a cache: it changes no result).
  int image_cache_mb = 1024;

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing; the
  // functions that take the options call it again.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

// One image prepared for refinement: a grey float pyramid (level 0 = the
// original resolution). Built once per image and shared by all its pairs.
class RefinementImage {
 public:
  RefinementImage() = default;
  RefinementImage(const cv::Mat& pixels, int levels);
  int levels() const { return static_cast<int>(pyramid_.size()); }
  const cv::Mat& level(int l) const { return pyramid_[l]; }
  cv::Size size() const { return pyramid_.empty() ? cv::Size() : pyramid_[0].size(); }
  size_t bytes() const;

 private:
  std::vector<cv::Mat> pyramid_;  // CV_32F
};

struct RefinedPoint {
  float x = 0, y = 0;  // refined location in B (network pixels)
  float ncc = 0;       // ZNCC of the final windows
  bool ok = false;     // converged and passed every check
};

// The refinement's window sums with AVX2 where the CPU has it (on by
// default; the same results up to float rounding). For tests and benchmarks.
void SetVectorRefinement(bool enabled);
bool VectorRefinementAvailable();

// Refines q0 for each p: A's window at p matched in B. `jacobians` (one per
// point, or empty for the identity) map A's window offsets to B's. Threads
// split the points.
std::vector<RefinedPoint> RefinePoints(const RefinementImage& a, const RefinementImage& b,
                                       const std::vector<cv::Point2f>& p, const std::vector<cv::Point2f>& q0,
                                       const std::vector<cv::Matx22f>& jacobians, const RefinementOptions& options);

// Counts of a refinement run, for logs and reports.
struct RefinementStats {
  int64_t input = 0;
  int64_t refined = 0;    // passed every check
  int64_t unrefined = 0;  // failed, kept as seeded (keep_unrefined)
  double mean_shift = 0;  // px moved by refinement, over refined matches
  void Add(const RefinementStats& o);
};

// Refines sampled correspondences (COLMAP pixels, score = certainty) in place:
// x2, y2 move, the score is multiplied by the ZNCC; failures are dropped or
// kept per options. `flow_ab` (original resolution, network pixels) gives
// the affine maps.
RefinementStats RefineCorrespondences(const RefinementImage& a, const RefinementImage& b, const cv::Mat& flow_ab,
                                      const RefinementOptions& options, std::vector<Correspondence>* matches);

}  // namespace rgm
