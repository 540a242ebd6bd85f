// Sparsification of a dense match into correspondences, as DKM: candidates
// drawn by certainty (certainties above a saturation count as 1, below a
// threshold are never drawn) from both directions, then balanced by a
// Gaussian KDE in the 4-D space of normalised (xA, yA, xB, yB): weights
// 1 / (1 + density), isolated candidates (density below a floor) all but
// dropped, the final draw without replacement.
#pragma once

#include <string>

#include <vector>

#include "matcher/dense_matcher.h"
#include "util/correspondence.h"

namespace rgm {

struct SamplingOptions {
  int num_matches = 8000;              // per pair, both directions together
  // Never draw below this certainty; < 0: the matcher's threshold
  // (DenseMatcherInterface::CertaintyThreshold).
  double min_certainty = -1;
  double certainty_saturation = 0.9;   // DKM's sample_thresh: above counts as 1
  bool balanced = true;                // KDE balancing (else: certainty-weighted draw only)
  double kde_bandwidth = 0.1;          // in normalised [-1, 1] coordinates
  int expansion = 4;                   // candidates drawn per final match
  double isolated_density = 10.0;      // KDE density under which a candidate is isolated
  int kde_reference_points = 4096;     // density estimated against at most this many candidates
  // Draw only pixels on a lattice of this step (original pixels; 0: any
  // pixel). Matches of different pairs then share their source locations
  // exactly, which lets tracks form (sfm/keypoint_merging.h).
  int lattice_step = 0;
  int seed = 0;

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing, the match
  // stage once per run (MatchStageOptions::Check), never per pair.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

// Matches in COLMAP pixel coordinates with their certainty as score.
std::vector<Correspondence> SampleMatches(const DenseMatch& match, const SamplingOptions& options);

}  // namespace rgm
