#include "matcher/keypoint_adjustment.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <map>
#include <numeric>

#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

struct Observation {
  int image;
  uint32_t keypoint;
};

}  // namespace

void KeypointAdjustmentOptions::Check() const {
  CheckOption(max_move > 0, "KeypointAdjustment.max_move", max_move, "must be positive");
  CheckOption(max_match_error >= 0, "KeypointAdjustment.max_match_error", max_match_error,
              "must not be negative (0: off)");
  RGM_CHECK(min_neighbours >= 3 && neighbour_radius > 0) << "KeypointAdjustmentOptions: min_neighbours >= 3, "
                                                            "neighbour_radius > 0";  // not flags
}

KeypointAdjustmentStats AdjustKeypoints(const std::vector<KeypointPairMatches>& pairs,
                                        const std::function<std::shared_ptr<const RefinementImage>(int)>& image,
                                        const RefinementOptions& refinement, const KeypointAdjustmentOptions& o,
                                        std::vector<AnchorPoints>* keypoints) {
  o.Check();
  refinement.Check();
  KeypointAdjustmentStats stats;
  const int num_images = static_cast<int>(keypoints->size());
  // Tracks by union-find over (image, keypoint), kept consistent as they
  // grow: two sets are joined only when they share no image (a union that
  // would put two keypoints of one image in a track is skipped), the pairs
  // with most matches first. Skipping whole conflicting components instead
  // left 32k of Herz-Jesus-P25's 73k observations out of every track.
  // degree = matches of each keypoint.
  std::vector<int64_t> offset(num_images + 1, 0);
  for (int i = 0; i < num_images; ++i) offset[i + 1] = offset[i] + static_cast<int64_t>((*keypoints)[i].size());
  std::vector<int64_t> parent(offset.back());
  std::iota(parent.begin(), parent.end(), 0);
  std::vector<int> degree(offset.back(), 0);
  const auto find = [&](int64_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<size_t> order(pairs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return pairs[a].matches.size() > pairs[b].matches.size(); });
  std::map<int64_t, std::vector<int>> images_of;  // root -> its images, sorted (sets of two or more)
  const auto images = [&](int64_t root, int image) -> std::vector<int> {
    const auto it = images_of.find(root);
    return it != images_of.end() ? it->second : std::vector<int>{image};
  };
  const auto image_of = [&](int64_t k) {
    return static_cast<int>(std::upper_bound(offset.begin(), offset.end(), k) - offset.begin()) - 1;
  };
  for (size_t q : order) {
    const auto& p = pairs[q];
    for (const auto& m : p.matches) {
      const int64_t a = offset[p.image1] + m[0], b = offset[p.image2] + m[1];
      ++degree[a];
      ++degree[b];
      const int64_t ra = find(a), rb = find(b);
      if (ra == rb) continue;
      const std::vector<int> ia = images(ra, image_of(ra)), ib = images(rb, image_of(rb));
      std::vector<int> joined;
      std::set_union(ia.begin(), ia.end(), ib.begin(), ib.end(), std::back_inserter(joined));
      if (joined.size() != ia.size() + ib.size()) continue;  // an image in both: not joined
      parent[ra] = rb;
      images_of.erase(ra);
      images_of[rb] = std::move(joined);
    }
  }
  std::map<int64_t, std::vector<Observation>> tracks;
  for (int i = 0; i < num_images; ++i) {
    for (int64_t k = offset[i]; k < offset[i + 1]; ++k) {
      if (degree[k] > 0) tracks[find(k)].push_back({i, static_cast<uint32_t>(k - offset[i])});
    }
  }
  // Reference of every consistent track; work grouped by (reference image, other image).
  struct Job {
    uint32_t reference, keypoint;
  };
  std::map<std::pair<int, int>, std::vector<Job>> jobs;
  std::map<std::pair<int, int>, std::vector<std::pair<cv::Point2f, cv::Point2f>>> known;
  for (const auto& [root, obs] : tracks) {
    if (obs.size() < 2) continue;  // consistent by construction
    ++stats.tracks;
    const Observation* ref = &obs[0];
    for (const Observation& ob : obs) {
      if (degree[offset[ob.image] + ob.keypoint] > degree[offset[ref->image] + ref->keypoint]) ref = &ob;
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
    const auto [r, t] = images;
    const LocalAffineField field(known[images], o.neighbour_radius);
    std::vector<cv::Point2f> p, q0;
    std::vector<cv::Matx22f> jac;
    std::vector<uint32_t> which;
    for (const Job& job : list) {
      const auto& a = (*keypoints)[r][job.reference];
      const auto& b = (*keypoints)[t][job.keypoint];
      cv::Matx22f m;
      if (!field.At(a[0], a[1], o.min_neighbours, &m)) continue;
      p.emplace_back(FromColmapPixel(a[0]), FromColmapPixel(a[1]));
      q0.emplace_back(FromColmapPixel(b[0]), FromColmapPixel(b[1]));
      jac.push_back(refinement.affine ? m : cv::Matx22f::eye());
      which.push_back(job.keypoint);
    }
    if (p.empty()) continue;
    const auto ref_image = image(r), other_image = image(t);
    RefinementOptions one_level = refinement;
    one_level.levels = 1;  // seeds are within a snap radius
    const std::vector<RefinedPoint> refined = RefinePoints(*ref_image, *other_image, p, q0, jac, one_level);
    for (size_t k = 0; k < refined.size(); ++k) {
      if (!refined[k].ok) continue;
      const double move = std::hypot(refined[k].x - q0[k].x, refined[k].y - q0[k].y);
      if (move > o.max_move) continue;
      moves.push_back({{t, which[k]}, {ToColmapPixel(refined[k].x), ToColmapPixel(refined[k].y)}});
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
                                const std::vector<AnchorPoints>& keypoints, double max_error) {
  int64_t dropped = 0;
  RefinementOptions one_level = refinement;
  one_level.levels = 1;
  for (KeypointPairMatches& pair : *pairs) {
    if (pair.matches.empty()) continue;
    const AnchorPoints& ka = keypoints[pair.image1];
    const AnchorPoints& kb = keypoints[pair.image2];
    std::vector<std::pair<cv::Point2f, cv::Point2f>> known;
    known.reserve(pair.matches.size());
    for (const auto& m : pair.matches) known.push_back({{ka[m[0]][0], ka[m[0]][1]}, {kb[m[1]][0], kb[m[1]][1]}});
    const LocalAffineField field(std::move(known), o.neighbour_radius);
    std::vector<cv::Point2f> p, q0;
    std::vector<cv::Matx22f> jac;
    std::vector<size_t> which;
    for (size_t k = 0; k < pair.matches.size(); ++k) {
      const auto& a = ka[pair.matches[k][0]];
      const auto& b = kb[pair.matches[k][1]];
      cv::Matx22f m;
      if (!field.At(a[0], a[1], o.min_neighbours, &m)) continue;
      p.emplace_back(FromColmapPixel(a[0]), FromColmapPixel(a[1]));
      q0.emplace_back(FromColmapPixel(b[0]), FromColmapPixel(b[1]));
      jac.push_back(refinement.affine ? m : cv::Matx22f::eye());
      which.push_back(k);
    }
    if (p.empty()) continue;
    const std::vector<RefinedPoint> refined =
        RefinePoints(*image(pair.image1), *image(pair.image2), p, q0, jac, one_level);
    std::vector<bool> drop(pair.matches.size(), false);
    for (size_t k = 0; k < refined.size(); ++k) {
      if (refined[k].ok && std::hypot(refined[k].x - q0[k].x, refined[k].y - q0[k].y) > max_error) drop[which[k]] = true;
    }
    size_t out = 0;
    for (size_t k = 0; k < pair.matches.size(); ++k) {
      if (!drop[k]) pair.matches[out++] = pair.matches[k];
    }
    dropped += static_cast<int64_t>(pair.matches.size() - out);
    pair.matches.resize(out);
  }
  return dropped;
}

}  // namespace rgm
