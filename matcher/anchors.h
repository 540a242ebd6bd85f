// Anchored keypoints: one fixed keypoint set per image, detected once at the
// original resolution where refinement is well conditioned (Shi-Tomasi
// corners with sub-pixel positions). Every pair looks the dense flow up at
// image 1's anchors, refines the end in image 2 (matcher/refinement.h) and
// snaps it to image 2's nearest anchor when close; both directions (image 2's
// anchors that image 1's already reached are not looked up again) are united
// one-to-one, closest snap first. A physical point then keeps the
// same keypoint in every pair, so COLMAP's tracks grow across views instead
// of ending after two (per-pair samples land in a different place each time).
#pragma once

#include <string>

#include <array>
#include <opencv2/core.hpp>
#include <vector>

#include "matcher/dense_matcher.h"
#include "matcher/refinement.h"
#include "util/correspondence.h"

namespace rgm {

// Keypoint positions in COLMAP pixels (the same type as db/database.h Keypoints).
using AnchorPoints = std::vector<std::array<float, 2>>;

struct AnchorOptions {
  int max_keypoints = 8000;     // corners per image (strongest first)
  double quality_level = 0.001;  // Shi-Tomasi: fraction of the strongest corner's response
  double min_distance = 3.0;     // px between corners
  int block_size = 3;            // Shi-Tomasi window
  bool subpixel = true;          // cv::cornerSubPix on the corners
  double snap_radius = 3.0;      // px: a refined end snaps to an anchor this close (docs/ACCURACY.md)
  // The snap radius times the flow's local scale where the other image sees
  // the point smaller (zoomed out, coarser pixels). Set by alignment for the
  // aligned pairs' look-ups (matcher/alignment.h), whose scale changes are
  // large: there a fixed radius in the coarser image costs a zoom's worth of
  // precision. Off for first passes (measured: fewer matches on far pairs).
  bool scaled_snap = false;
  // Anchors whose flow is less certain are not looked up; < 0: the matcher's
  // threshold (DenseMatcherInterface::CertaintyThreshold).
  double min_certainty = -1;
  // Refined ends with no anchor within snap_radius: dropped (false), or kept
  // as extra keypoints of that image, merged across pairs in cells (true).
  bool keep_unsnapped = false;

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing, the match
  // stage once per run (MatchStageOptions::Check); DetectAnchors and
  // MatchAnchors, called per image and per pair, do not.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

// Anchors of one image in COLMAP pixels, sorted by position (deterministic).
AnchorPoints DetectAnchors(const RefinementImage& image, const AnchorOptions& options);

struct AnchorMatchStats {
  int64_t looked_up = 0;  // anchors certain enough, both directions
  int64_t out_of_reach = 0;  // of those, no anchor of the other image within reach: not refined (would not snap)
  int64_t refined = 0;    // passed the refinement's checks
  int64_t snapped = 0;    // refined ends that found an anchor
  int64_t matches = 0;    // after the one-to-one union
  void Add(const AnchorMatchStats& o);
};

// Matches between the anchors of A and B (COLMAP pixels: an end that snapped
// carries its anchor's exact coordinates; with keep_unsnapped, the others
// carry their refined position). Score = certainty x ZNCC.
std::vector<Correspondence> MatchAnchors(const DenseMatch& dense, const AnchorPoints& anchors_a,
                                         const AnchorPoints& anchors_b, const RefinementImage& image_a,
                                         const RefinementImage& image_b, const AnchorOptions& options,
                                         const RefinementOptions& refinement, AnchorMatchStats* stats);

}  // namespace rgm
