#include "sfm/keypoint_merging.h"

#include <sstream>

#include <algorithm>
#include <functional>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "util/logging.h"

#include "util/options.h"

namespace rgm {

void KeypointMergeOptions::Check() const {
  CheckOption(cell_size > 0, "Tracks.cell_size", cell_size, "must be positive");
  CheckOption(max_keypoints > 0, "Tracks.max_keypoints", max_keypoints, "must be positive");
}
namespace {

struct Cell {
  double sx = 0, sy = 0, sw = 0;
  int32_t id = -1;
};

inline int64_t CellKey(float x, float y, double cell) {
  const int64_t cx = static_cast<int64_t>(std::floor(x / cell));
  const int64_t cy = static_cast<int64_t>(std::floor(y / cell));
  return (cy << 32) ^ (cx & 0xffffffff);
}

}  // namespace

MergedMatches MergeCorrespondences(int num_images, const std::vector<PairCorrespondences>& pairs,
                                   const KeypointMergeOptions& o, const std::vector<Keypoints>* fixed) {
  RGM_CHECK(o.cell_size > 0) << "cell size must be positive";
  RGM_CHECK(!fixed || static_cast<int>(fixed->size()) == num_images) << "fixed keypoints of every image needed";
  // Fixed keypoints by their exact coordinates.
  std::vector<std::unordered_map<uint64_t, int32_t>> fixed_ids(num_images);
  if (fixed) {
    for (int i = 0; i < num_images; ++i) {
      for (size_t k = 0; k < (*fixed)[i].size(); ++k) {
        fixed_ids[i].emplace(ExactPointKey((*fixed)[i][k][0], (*fixed)[i][k][1]), static_cast<int32_t>(k));
      }
    }
  }
  const auto fixed_id = [&](int image, float x, float y) {
    if (fixed_ids[image].empty()) return -1;
    const auto it = fixed_ids[image].find(ExactPointKey(x, y));
    return it == fixed_ids[image].end() ? -1 : it->second;
  };
  std::vector<std::unordered_map<int64_t, Cell>> cells(num_images);
  const auto add = [&](int image, float x, float y, double w) {
    if (fixed_id(image, x, y) >= 0) return;
    Cell& cell = cells[image][CellKey(x, y, o.cell_size)];
    cell.sx += w * x;
    cell.sy += w * y;
    cell.sw += w;
  };
  for (const auto& p : pairs) {
    RGM_CHECK(p.image1 >= 0 && p.image1 < num_images && p.image2 >= 0 && p.image2 < num_images && p.image1 != p.image2)
        << "bad image indices in pair";
    for (const Correspondence& c : p.matches) {
      const double w = std::max(1e-6f, c.score);
      add(p.image1, c.x1, c.y1, w);
      add(p.image2, c.x2, c.y2, w);
    }
  }
  MergedMatches out;
  out.keypoints.resize(num_images);
  for (int i = 0; i < num_images; ++i) {
    if (fixed) out.keypoints[i] = (*fixed)[i];
    std::vector<Cell*> order;
    order.reserve(cells[i].size());
    for (auto& [key, cell] : cells[i]) order.push_back(&cell);
    if (static_cast<int>(order.size()) > o.max_keypoints) {
      std::nth_element(order.begin(), order.begin() + o.max_keypoints, order.end(),
                       [](const Cell* a, const Cell* b) { return a->sw > b->sw; });
      order.resize(o.max_keypoints);
    }
    // Stable keypoint order: by position.
    std::sort(order.begin(), order.end(), [](const Cell* a, const Cell* b) {
      const double ay = a->sy / a->sw, by = b->sy / b->sw;
      return ay != by ? ay < by : a->sx / a->sw < b->sx / b->sw;
    });
    for (Cell* c : order) {
      c->id = static_cast<int32_t>(out.keypoints[i].size());
      out.keypoints[i].push_back({static_cast<float>(c->sx / c->sw), static_cast<float>(c->sy / c->sw)});
    }
  }
  double snap_sum = 0;
  int64_t snap_count = 0;
  for (const auto& p : pairs) {
    // Summed support of each keypoint link of this pair.
    std::unordered_map<uint64_t, double> links;
    const auto keypoint_id = [&](int image, float x, float y) {
      const int32_t f = fixed_id(image, x, y);
      return f >= 0 ? f : cells[image].find(CellKey(x, y, o.cell_size))->second.id;
    };
    for (const Correspondence& c : p.matches) {
      const int32_t ia = keypoint_id(p.image1, c.x1, c.y1), ib = keypoint_id(p.image2, c.x2, c.y2);
      if (ia < 0 || ib < 0) continue;
      const auto& ka = out.keypoints[p.image1][ia];
      const auto& kb = out.keypoints[p.image2][ib];
      snap_sum += std::hypot(ka[0] - c.x1, ka[1] - c.y1) + std::hypot(kb[0] - c.x2, kb[1] - c.y2);
      snap_count += 2;
      const uint64_t key = (static_cast<uint64_t>(ia) << 32) | static_cast<uint32_t>(ib);
      links[key] += std::max(1e-6f, c.score);
    }
    std::vector<std::pair<double, uint64_t>> ranked;
    ranked.reserve(links.size());
    for (const auto& [key, support] : links) ranked.emplace_back(support, key);
    std::sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    std::vector<char> used1(out.keypoints[p.image1].size(), 0), used2(out.keypoints[p.image2].size(), 0);
    MergedMatches::Pair merged{p.image1, p.image2, {}};
    for (const auto& [support, key] : ranked) {
      const uint32_t a = static_cast<uint32_t>(key >> 32), b = static_cast<uint32_t>(key & 0xffffffff);
      if (used1[a] || used2[b]) continue;
      used1[a] = used2[b] = 1;
      merged.matches.push_back({a, b});
    }
    std::sort(merged.matches.begin(), merged.matches.end());
    out.pairs.push_back(std::move(merged));
  }
  out.mean_snap_distance = snap_count > 0 ? snap_sum / snap_count : 0.0;
  return out;
}

TrackStats ComputeTrackStats(const std::vector<Keypoints>& keypoints, const std::vector<MergedMatches::Pair>& pairs) {
  // Union-find over (image, keypoint).
  std::vector<int64_t> offset(keypoints.size() + 1, 0);
  for (size_t i = 0; i < keypoints.size(); ++i) offset[i + 1] = offset[i] + keypoints[i].size();
  std::vector<int64_t> parent(offset.back());
  std::iota(parent.begin(), parent.end(), 0);
  std::function<int64_t(int64_t)> find = [&](int64_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<char> matched(offset.back(), 0);
  for (const auto& p : pairs) {
    for (const auto& m : p.matches) {
      const int64_t a = offset[p.image1] + m[0], b = offset[p.image2] + m[1];
      matched[a] = matched[b] = 1;
      parent[find(a)] = find(b);
    }
  }
  std::unordered_map<int64_t, std::vector<int>> members;
  for (size_t i = 0; i < keypoints.size(); ++i) {
    for (int64_t k = offset[i]; k < offset[i + 1]; ++k) {
      if (matched[k]) members[find(k)].push_back(static_cast<int>(i));
    }
  }
  TrackStats stats;
  int64_t total = 0;
  for (auto& [root, images] : members) {
    std::sort(images.begin(), images.end());
    // A component with two keypoints in one image is not a consistent track.
    if (std::adjacent_find(images.begin(), images.end()) != images.end()) continue;
    total += images.size();
    ++stats.num_tracks;
  }
  stats.mean_length = stats.num_tracks > 0 ? static_cast<double>(total) / stats.num_tracks : 0.0;
  return stats;
}

std::string KeypointMergeOptions::Fingerprint() const {
  std::ostringstream out;
  out << "cell=" << cell_size << " max=" << max_keypoints;
  return out.str();
}

}  // namespace rgm
