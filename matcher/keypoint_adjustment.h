// Multi-view keypoint adjustment (the idea of Pixel-Perfect SfM and
// Detector-Free SfM, done with the same full-resolution refinement):
// anchored keypoints are corners detected in each image on its own, so the
// same physical point sits up to a snap radius apart in two views, and every
// pair match carries that error. Here each track of matched keypoints (grown
// by union over the matches, strongest pairs first, never joining two sets
// that share an image: at most one keypoint per image) gets one reference
// observation (the keypoint with the most matches); every other observation
// is refined against the reference's window (matcher/refinement.h, window
// warped by the local affine map fitted to the neighbouring tracks of the
// same two images) and moved to where it lands. Observations whose
// refinement fails keep their position. All keypoints of a track then show
// the reference's physical point, in every pair at once.
#pragma once

#include <string>

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "matcher/anchors.h"
#include "matcher/refinement.h"

namespace rgm {

struct KeypointAdjustmentOptions {
  bool enabled = true;
  double max_move = 4.0;         // px: an observation moves at most this far (else it keeps its place)
  // px: after adjustment, matches re-refined and dropped when they land
  // farther than this from their keypoint (DropInconsistentMatches; 0: off).
  double max_match_error = 1.0;
  int min_neighbours = 6;        // tracks of the same two images around a point, to fit its affine window
  double neighbour_radius = 48;  // px in the reference image

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing; the
  // functions that take the options call it again.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

struct KeypointAdjustmentStats {
  int64_t tracks = 0;        // consistent tracks of two or more observations
  int64_t observations = 0;  // non-reference observations
  int64_t moved = 0;         // refined and moved
  double mean_move = 0;      // px, over the moved ones
};

struct KeypointPairMatches {
  int image1 = 0, image2 = 0;
  std::vector<std::array<uint32_t, 2>> matches;  // keypoint indices
};

// Adjusts `keypoints` (per image, COLMAP pixels) in place. `image(i)` gives
// the prepared full-resolution image i (called once per image pair needed).
KeypointAdjustmentStats AdjustKeypoints(const std::vector<KeypointPairMatches>& pairs,
                                        const std::function<std::shared_ptr<const RefinementImage>(int)>& image,
                                        const RefinementOptions& refinement,
                                        const KeypointAdjustmentOptions& options,
                                        std::vector<AnchorPoints>* keypoints);

// After adjustment: every match re-refined from its first keypoint's window
// (affine map from the pair's other matches), seeded at its second keypoint;
// a match whose refinement lands more than options.max_match_error px from that keypoint
// is dropped (a snap to a neighbouring corner that adjustment could not move,
// its track holding that corner's own point). Matches whose window cannot be
// fitted or refined are kept. Returns the number dropped (max_match_error 0:
// none, nothing refined).
int64_t DropInconsistentMatches(std::vector<KeypointPairMatches>* pairs,
                                const std::function<std::shared_ptr<const RefinementImage>(int)>& image,
                                const RefinementOptions& refinement, const KeypointAdjustmentOptions& options,
                                const std::vector<AnchorPoints>& keypoints);

}  // namespace rgm
