#include "matcher/guided.h"

#include <sstream>

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/core.hpp>
#include <unordered_map>

#include "matcher/local_geometry.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

struct End {
  float x, y, score;
};

// For each pair, its ends in one image keyed by coordinates -> the other end.
using EndMap = std::unordered_map<uint64_t, End>;

}  // namespace

void GuidedOptions::Check() const {
  CheckOption(rounds >= 1, "Guided.rounds", rounds, "must be at least 1");
  CheckOption(min_neighbours >= 3, "Guided.min_neighbours", min_neighbours, "must be at least 3");
  CheckOption(neighbour_radius > 0, "Guided.neighbour_radius", neighbour_radius, "must be positive");
}

void GuidedStats::Add(const GuidedStats& o) {
  proposed += o.proposed;
  verified += o.verified;
}

std::vector<std::vector<Correspondence>> ProposeThroughTracks(const std::vector<std::pair<int, int>>& pairs,
                                                              const std::vector<std::vector<Correspondence>>& matches) {
  RGM_CHECK(pairs.size() == matches.size()) << "one match list per pair";
  // maps[p][0]: ends in image1 -> end in image2; maps[p][1]: the reverse.
  std::vector<std::array<EndMap, 2>> maps(pairs.size());
  std::map<std::pair<int, int>, size_t> index;
  for (size_t p = 0; p < pairs.size(); ++p) {
    index[pairs[p]] = p;
    for (const Correspondence& c : matches[p]) {
      maps[p][0][ExactPointKey(c.x1, c.y1)] = {c.x2, c.y2, c.score};
      maps[p][1][ExactPointKey(c.x2, c.y2)] = {c.x1, c.y1, c.score};
    }
  }
  // The index of pair (u, v) as stored, and whether it is stored as (v, u).
  const auto find = [&](int u, int v, bool* flipped) -> int64_t {
    auto it = index.find({u, v});
    *flipped = false;
    if (it == index.end()) {
      it = index.find({v, u});
      *flipped = true;
    }
    return it == index.end() ? -1 : static_cast<int64_t>(it->second);
  };
  int num_images = 0;
  for (const auto& [i, j] : pairs) num_images = std::max({num_images, i + 1, j + 1});
  std::vector<std::vector<Correspondence>> out(pairs.size());
  for (size_t p = 0; p < pairs.size(); ++p) {
    const auto [i, j] = pairs[p];
    std::unordered_map<uint64_t, Correspondence> best;  // by end in i
    for (int k = 0; k < num_images; ++k) {
      if (k == i || k == j) continue;
      bool flip_ik = false, flip_kj = false;
      const int64_t ik = find(i, k, &flip_ik), kj = find(k, j, &flip_kj);
      if (ik < 0 || kj < 0) continue;
      // Ends in k -> end in j: map [0] of (k, j), or map [1] of (j, k).
      const EndMap& from_k = maps[kj][flip_kj ? 1 : 0];
      for (const Correspondence& c : matches[ik]) {
        const float xi = flip_ik ? c.x2 : c.x1, yi = flip_ik ? c.y2 : c.y1;
        const float xk = flip_ik ? c.x1 : c.x2, yk = flip_ik ? c.y1 : c.y2;
        const auto it = from_k.find(ExactPointKey(xk, yk));
        if (it == from_k.end()) continue;
        const End& in_j = it->second;
        const float score = c.score * in_j.score;
        auto& slot = best[ExactPointKey(xi, yi)];
        if (score > slot.score) slot = {xi, yi, in_j.x, in_j.y, score};
      }
    }
    const EndMap& direct = maps[p][0];
    for (const auto& [key, c] : best) {
      if (!direct.count(key)) out[p].push_back(c);
    }
    std::sort(out[p].begin(), out[p].end(), [](const Correspondence& a, const Correspondence& b) {
      return a.y1 != b.y1 ? a.y1 < b.y1 : a.x1 < b.x1;
    });
  }
  return out;
}

std::vector<Correspondence> VerifyProposals(const std::vector<Correspondence>& proposals,
                                            const std::vector<Correspondence>& existing,
                                            const RefinementImage& image_a, const RefinementImage& image_b,
                                            const AnchorOptions& anchors, const RefinementOptions& refinement,
                                            const GuidedOptions& o, GuidedStats* stats) {
  GuidedStats local;
  local.proposed = static_cast<int64_t>(proposals.size());
  // Local affine maps from every known point pair of (A, B).
  std::vector<std::pair<cv::Point2f, cv::Point2f>> known;
  for (const auto* list : {&existing, &proposals}) {
    for (const Correspondence& c : *list) known.push_back({{c.x1, c.y1}, {c.x2, c.y2}});
  }
  const LocalAffineField field(std::move(known), o.neighbour_radius);
  std::vector<cv::Point2f> p, q0;
  std::vector<cv::Matx22f> jac;
  std::vector<size_t> which;
  for (size_t n = 0; n < proposals.size(); ++n) {
    const Correspondence& c = proposals[n];
    cv::Matx22f m;
    if (!field.At(c.x1, c.y1, o.min_neighbours, &m)) continue;
    p.emplace_back(FromColmapPixel(c.x1), FromColmapPixel(c.y1));
    q0.emplace_back(FromColmapPixel(c.x2), FromColmapPixel(c.y2));
    jac.push_back(refinement.affine ? m : cv::Matx22f::eye());
    which.push_back(n);
  }
  const std::vector<RefinedPoint> refined = RefinePoints(image_a, image_b, p, q0, jac, refinement);
  std::vector<Correspondence> out;
  for (size_t k = 0; k < which.size(); ++k) {
    if (!refined[k].ok) continue;
    const Correspondence& c = proposals[which[k]];
    const float x = ToColmapPixel(refined[k].x), y = ToColmapPixel(refined[k].y);
    if (std::hypot(x - c.x2, y - c.y2) > anchors.snap_radius) continue;
    out.push_back({c.x1, c.y1, c.x2, c.y2, c.score * std::max(refined[k].ncc, 1e-3f)});
  }
  local.verified = static_cast<int64_t>(out.size());
  if (stats) stats->Add(local);
  return out;
}

std::string GuidedOptions::Fingerprint() const {
  std::ostringstream out;
  out << "guided=" << enabled << " rounds=" << rounds << " nb=" << min_neighbours << " r=" << neighbour_radius;
  return out.str();
}

}  // namespace rgm
