// Guided matching through tracks: a second pass over the pairs after every
// pair has been matched once. Where image i's anchor a matches anchor b of a
// third image k, and b matches c in image j, (a, c) is proposed for the pair
// (i, j), even when the network's flow of (i, j) itself missed it (pairs far
// apart, where the flow fails first). Every proposal is verified in the pair's
// own images by the full-resolution refinement (matcher/refinement.h), its
// window warped by the local affine map fitted to the neighbouring
// proposals; only refined ends that land on c (within the snap radius) are
// kept. The result is direct, photometrically checked matches, not copies of
// the tracks.
#pragma once

#include <string>

#include <vector>

#include "matcher/anchors.h"
#include "matcher/refinement.h"
#include "util/correspondence.h"

namespace rgm {

struct GuidedOptions {
  bool enabled = true;      // run the guided pass after the first matching pass
  int rounds = 3;           // each round chains through the matches of the rounds before
  int min_neighbours = 6;   // proposals around a needed to fit its local affine map
  double neighbour_radius = 48;  // px in image i

  // Each bad value a UserError naming its flag (the fields that are not
  // flags: a programmer's error). Commands call it after parsing; the
  // functions that take the options call it again.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

struct GuidedStats {
  int64_t proposed = 0;  // new (a, c) proposals
  int64_t verified = 0;  // refined onto c
  void Add(const GuidedStats& o);
};

// One pair's proposals `proposals` (x1, y1 in A, x2, y2 in B, COLMAP pixels;
// score = that of the chain) verified against the images; `existing` (the pair's
// matches) helps fit the local affine maps. Returns the verified matches,
// score = ZNCC x the chain's score.
std::vector<Correspondence> VerifyProposals(const std::vector<Correspondence>& proposals,
                                            const std::vector<Correspondence>& existing,
                                            const RefinementImage& image_a, const RefinementImage& image_b,
                                            const AnchorOptions& anchors, const RefinementOptions& refinement,
                                            const GuidedOptions& options, GuidedStats* stats);

// Proposals for every pair from chains through a third image: pairs[p] is
// (image1, image2) with matches[p] in COLMAP pixels; an end joins a chain
// when its coordinates equal exactly those of the other pair's end in the
// shared image (anchors). Matches of a pair itself are not proposed again.
// Score of a proposal: the best product of its two links' scores over the
// third images; one proposal per end in image1.
std::vector<std::vector<Correspondence>> ProposeThroughTracks(const std::vector<std::pair<int, int>>& pairs,
                                                              const std::vector<std::vector<Correspondence>>& matches);

}  // namespace rgm
