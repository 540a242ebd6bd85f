// From dense per-pair correspondences to shared per-image keypoints.
//
// A dense matcher gives every pair its own sub-pixel locations; written as
// they come, every track has length 2 and few images register. Here the
// locations of each image over all its pairs are quantised to square cells
// of `cell_size` pixels; a cell's keypoint is the score-weighted mean of the
// locations that fell in it (as hloc's match_dense). Keypoints per image are
// capped (cells with the most support win), and each pair keeps at most one
// match per keypoint: candidate (keypoint1, keypoint2) links are scored by
// their summed support and accepted greedily, best first, when neither end
// is taken yet (a mutual-best assignment).
#pragma once

#include <string>

#include <array>
#include <cstdint>
#include <vector>

#include "db/database.h"
#include "util/correspondence.h"

namespace rgm {

struct PairCorrespondences {
  int image1 = 0;  // indices into the image list
  int image2 = 0;
  std::vector<Correspondence> matches;
};

struct KeypointMergeOptions {
  double cell_size = 2.0;       // pixels of the original image (measured: docs/TRACKS.md)
  int max_keypoints = 65536;    // per image (dense matchers give many)

  // Each bad value a UserError naming its --Tracks.* flag.
  void Check() const;
  // What of these options changes the results, as text: a cached result is
  // reused only under the same fingerprint (never threads, paths or cache
  // sizes). tests/pipeline/fingerprint_test.cc changes each field.
  std::string Fingerprint() const;
};

struct MergedMatches {
  std::vector<Keypoints> keypoints;  // per image
  struct Pair {
    int image1, image2;
    FeatureMatches matches;
  };
  std::vector<Pair> pairs;
  // Mean distance (px) from an input location to the keypoint it became.
  double mean_snap_distance = 0;
};

// With `fixed` (one keypoint list per image, e.g. anchored keypoints), a
// location equal to a fixed keypoint's coordinates becomes that keypoint;
// fixed keypoints keep their ids (0, 1, ...) and come first, cell keypoints
// of the other locations follow them.
MergedMatches MergeCorrespondences(int num_images, const std::vector<PairCorrespondences>& pairs,
                                   const KeypointMergeOptions& options, const std::vector<Keypoints>* fixed = nullptr);

// Mean length of the tracks the matches imply (connected components of
// matched keypoints that hold no two keypoints of one image), and their count.
struct TrackStats {
  double mean_length = 0;
  int64_t num_tracks = 0;
};
TrackStats ComputeTrackStats(const std::vector<Keypoints>& keypoints, const std::vector<MergedMatches::Pair>& pairs);

}  // namespace rgm
