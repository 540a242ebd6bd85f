#include "matcher/keypoint_adjustment.h"

#include <sstream>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <map>
#include <numeric>
#include <optional>

#include "matcher/local_geometry.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {

void KeypointAdjustmentOptions::Check() const {
  CheckOption(max_move > 0, "KeypointAdjustment.max_move", max_move, "must be positive");
  CheckOption(max_match_error >= 0, "KeypointAdjustment.max_match_error", max_match_error,
              "must not be negative (0: off)");
  RGM_CHECK(min_neighbours >= 3 && neighbour_radius > 0) << "KeypointAdjustmentOptions: min_neighbours >= 3, "
                                                            "neighbour_radius > 0";  // not flags
}

namespace {

struct Observation {
  int image;
  uint32_t keypoint;
};

// Matched keypoints grouped into tracks. Keypoint k of image i is entry
// offset[i] + k; degree = its matches.
struct Tracks {
  std::vector<int64_t> offset;
  std::vector<int> degree;
  std::vector<std::vector<Observation>> tracks;  // two or more observations, at most one per image
};

// Tracks by union-find over (image, keypoint), kept consistent as they grow:
// two sets are joined only when they share no image (a union that would put
// two keypoints of one image in a track is skipped), the pairs with most
// matches first. Skipping whole conflicting components instead left 32k of
// Herz-Jesus-P25's 73k observations out of every track.
Tracks ConsistentTracks(const std::vector<KeypointPairMatches>& pairs, const std::vector<AnchorPoints>& keypoints) {
  const int num_images = static_cast<int>(keypoints.size());
  Tracks t;
  t.offset.assign(num_images + 1, 0);
  for (int i = 0; i < num_images; ++i) t.offset[i + 1] = t.offset[i] + static_cast<int64_t>(keypoints[i].size());
  std::vector<int64_t> parent(t.offset.back());
  std::iota(parent.begin(), parent.end(), 0);
  t.degree.assign(t.offset.back(), 0);
  const auto find = [&](int64_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<size_t> order(pairs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return pairs[a].matches.size() > pairs[b].matches.size(); });
  std::map<int64_t, std::vector<int>> images_of;  // root -> its images, sorted (sets of two or more)
  const auto images = [&](int64_t root) -> std::vector<int> {
    const auto it = images_of.find(root);
    if (it != images_of.end()) return it->second;
    return {static_cast<int>(std::upper_bound(t.offset.begin(), t.offset.end(), root) - t.offset.begin()) - 1};
  };
  for (size_t q : order) {
    const auto& p = pairs[q];
    for (const auto& m : p.matches) {
      const int64_t a = t.offset[p.image1] + m[0], b = t.offset[p.image2] + m[1];
      ++t.degree[a];
      ++t.degree[b];
      const int64_t ra = find(a), rb = find(b);
      if (ra == rb) continue;
      const std::vector<int> ia = images(ra), ib = images(rb);
      std::vector<int> joined;
      std::set_union(ia.begin(), ia.end(), ib.begin(), ib.end(), std::back_inserter(joined));
      if (joined.size() != ia.size() + ib.size()) continue;  // an image in both: not joined
      parent[ra] = rb;
      images_of.erase(ra);
      images_of[rb] = std::move(joined);
    }
  }
  std::map<int64_t, std::vector<Observation>> by_root;
  for (int i = 0; i < num_images; ++i) {
    for (int64_t k = t.offset[i]; k < t.offset[i + 1]; ++k) {
      if (t.degree[k] > 0) by_root[find(k)].push_back({i, static_cast<uint32_t>(k - t.offset[i])});
    }
  }
  for (auto& [root, obs] : by_root) {
    if (obs.size() >= 2) t.tracks.push_back(std::move(obs));
  }
  return t;
}

// Keypoint pairs (indices into `ka`, `kb`) refined from A's window at the
// first, seeded at the second, the window warped by `field` (one level: the
// seeds are within a snap radius). Pairs where the field has too few
// neighbours are not refined: nullopt.
std::vector<std::optional<RefinedPoint>> RefineAlongField(const LocalAffineField& field, const AnchorPoints& ka,
                                                          const AnchorPoints& kb,
                                                          const std::vector<std::array<uint32_t, 2>>& index_pairs,
                                                          const RefinementImage& a, const RefinementImage& b,
                                                          const RefinementOptions& refinement,
                                                          const KeypointAdjustmentOptions& o) {
  std::vector<cv::Point2f> p, q0;
  std::vector<cv::Matx22f> jac;
  std::vector<size_t> which;
  for (size_t k = 0; k < index_pairs.size(); ++k) {
    const auto& pa = ka[index_pairs[k][0]];
    const auto& pb = kb[index_pairs[k][1]];
    cv::Matx22f m;
    if (!field.At(pa[0], pa[1], o.min_neighbours, &m)) continue;
    p.emplace_back(FromColmapPixel(pa[0]), FromColmapPixel(pa[1]));
    q0.emplace_back(FromColmapPixel(pb[0]), FromColmapPixel(pb[1]));
    jac.push_back(refinement.affine ? m : cv::Matx22f::eye());
    which.push_back(k);
  }
  std::vector<std::optional<RefinedPoint>> out(index_pairs.size());
  if (p.empty()) return out;
  RefinementOptions one_level = refinement;
  one_level.levels = 1;
  const std::vector<RefinedPoint> refined = RefinePoints(a, b, p, q0, jac, one_level);
  for (size_t k = 0; k < refined.size(); ++k) out[which[k]] = refined[k];
  return out;
}

// The distance from a refined point to its seed, keypoint `b` (COLMAP pixels).
double MoveFrom(const RefinedPoint& r, const std::array<float, 2>& b) {
  return std::hypot(r.x - FromColmapPixel(b[0]), r.y - FromColmapPixel(b[1]));
}

}  // namespace

KeypointAdjustmentStats AdjustKeypoints(const std::vector<KeypointPairMatches>& pairs,
                                        const std::function<std::shared_ptr<const RefinementImage>(int)>& image,
                                        const RefinementOptions& refinement, const KeypointAdjustmentOptions& o,
                                        std::vector<AnchorPoints>* keypoints) {
  o.Check();
  refinement.Check();
  KeypointAdjustmentStats stats;
  const Tracks t = ConsistentTracks(pairs, *keypoints);
  // Reference of every track (its most matched keypoint); work grouped by
  // (reference image, other image) as keypoint pairs (reference, other).
  std::map<std::pair<int, int>, std::vector<std::array<uint32_t, 2>>> jobs;
  std::map<std::pair<int, int>, std::vector<std::pair<cv::Point2f, cv::Point2f>>> known;
  for (const auto& obs : t.tracks) {
    ++stats.tracks;
    const Observation* ref = &obs[0];
    for (const Observation& ob : obs) {
      if (t.degree[t.offset[ob.image] + ob.keypoint] > t.degree[t.offset[ref->image] + ref->keypoint]) ref = &ob;
    }
    for (const Observation& ob : obs) {
      if (&ob == ref) continue;
      jobs[{ref->image, ob.image}].push_back({ref->keypoint, ob.keypoint});
      ++stats.observations;
    }
    // Every two observations of the track are a known point pair of their images.
    for (const Observation& u : obs) {
      for (const Observation& v : obs) {
        if (u.image == v.image) continue;
        const auto& a = (*keypoints)[u.image][u.keypoint];
        const auto& b = (*keypoints)[v.image][v.keypoint];
        known[{u.image, v.image}].push_back({{a[0], a[1]}, {b[0], b[1]}});
      }
    }
  }
  // Refinement per image pair; moves are applied after all are computed, so
  // every refinement sees the detected positions.
  std::vector<std::pair<Observation, std::array<float, 2>>> moves;
  double moved_sum = 0;
  for (const auto& [images, list] : jobs) {
    const auto [r, other] = images;
    const LocalAffineField field(known[images], o.neighbour_radius);
    const auto refined = RefineAlongField(field, (*keypoints)[r], (*keypoints)[other], list, *image(r), *image(other),
                                          refinement, o);
    for (size_t k = 0; k < list.size(); ++k) {
      if (!refined[k] || !refined[k]->ok) continue;
      const double move = MoveFrom(*refined[k], (*keypoints)[other][list[k][1]]);
      if (move > o.max_move) continue;
      moves.push_back({{other, list[k][1]}, {ToColmapPixel(refined[k]->x), ToColmapPixel(refined[k]->y)}});
      moved_sum += move;
    }
  }
  for (const auto& [ob, position] : moves) (*keypoints)[ob.image][ob.keypoint] = position;
  stats.moved = static_cast<int64_t>(moves.size());
  stats.mean_move = moves.empty() ? 0.0 : moved_sum / moves.size();
  return stats;
}

int64_t DropInconsistentMatches(std::vector<KeypointPairMatches>* pairs,
                                const std::function<std::shared_ptr<const RefinementImage>(int)>& image,
                                const RefinementOptions& refinement, const KeypointAdjustmentOptions& o,
                                const std::vector<AnchorPoints>& keypoints) {
  int64_t dropped = 0;
  if (o.max_match_error <= 0) return dropped;  // off
  for (KeypointPairMatches& pair : *pairs) {
    if (pair.matches.empty()) continue;
    const AnchorPoints& ka = keypoints[pair.image1];
    const AnchorPoints& kb = keypoints[pair.image2];
    std::vector<std::pair<cv::Point2f, cv::Point2f>> known;
    known.reserve(pair.matches.size());
    for (const auto& m : pair.matches) known.push_back({{ka[m[0]][0], ka[m[0]][1]}, {kb[m[1]][0], kb[m[1]][1]}});
    const LocalAffineField field(std::move(known), o.neighbour_radius);
    const auto refined =
        RefineAlongField(field, ka, kb, pair.matches, *image(pair.image1), *image(pair.image2), refinement, o);
    size_t out = 0;
    for (size_t k = 0; k < pair.matches.size(); ++k) {
      const bool off = refined[k] && refined[k]->ok && MoveFrom(*refined[k], kb[pair.matches[k][1]]) > o.max_match_error;
      if (!off) pair.matches[out++] = pair.matches[k];
    }
    dropped += static_cast<int64_t>(pair.matches.size() - out);
    pair.matches.resize(out);
  }
  return dropped;
}

std::string KeypointAdjustmentOptions::Fingerprint() const {
  std::ostringstream out;
  out << "adjust=" << enabled << "/" << max_move << "/" << min_neighbours << "/" << neighbour_radius << "/"
      << max_match_error;
  return out.str();
}

}  // namespace rgm
