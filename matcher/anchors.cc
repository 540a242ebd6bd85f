#include "matcher/anchors.h"

#include <sstream>

#include <algorithm>
#include <cmath>
#include <tuple>
#include <unordered_map>
#include <opencv2/imgproc.hpp>

#include "util/logging.h"
#include "util/options.h"
#include "util/point_grid.h"

namespace rgm {
namespace {

// Nearest-anchor look-ups: snapping (within the snap radius) and the reach
// check (the snap radius plus the refinement's largest move) on one grid of
// cells of the larger.
using AnchorGrid = PointGrid;

// One candidate link between an anchor of A and one of B (or an unsnapped end).
struct Link {
  int a, b;          // anchor indices, -1 where the end did not snap
  float x, y;        // the unsnapped end's refined position (COLMAP pixels)
  double snap;       // snap distance (px)
  float score;
};

// Anchors of `src` (but those marked in `skip`, when given) looked up in
// `flow`, refined in `dst` and snapped to its anchors. Links are (src index,
// dst index).
void LookUp(const FlowField& flow, const AnchorPoints& src, const AnchorPoints& dst,
            const AnchorGrid& dst_grid, bool check_reach, const RefinementImage& image_src,
            const RefinementImage& image_dst,
            const AnchorOptions& o, const RefinementOptions& r, const std::vector<char>& skip, std::vector<Link>* links,
            AnchorMatchStats* stats) {
  std::vector<int> index;
  std::vector<cv::Point2f> p, q0;
  std::vector<cv::Matx22f> jac;
  std::vector<float> cert, radius;
  for (size_t i = 0; i < src.size(); ++i) {
    if (!skip.empty() && skip[i]) continue;
    const float x = FromColmapPixel(src[i][0]), y = FromColmapPixel(src[i][1]);
    const float c = flow.Certainty(x, y);
    if (c < o.min_certainty) continue;
    const cv::Vec2f f = flow.Flow(x, y);
    const float qx = x + f[0], qy = y + f[1];
    if (qx < 0 || qy < 0 || qx > image_dst.size().width - 1 || qy > image_dst.size().height - 1) continue;
    const cv::Matx22f j = flow.Jacobian(x, y, static_cast<float>(r.window / 2));
    // With scaled_snap, where the other image sees the point smaller (zoomed out), its pixels are coarser:
    // the snap radius shrinks with the scale, so that an anchor is taken only as close as snap_radius of
    // this image's pixels.
    const double scale = o.scaled_snap ? std::sqrt(std::abs(static_cast<double>(cv::determinant(j)))) : 1.0;
    const float snap = static_cast<float>(o.snap_radius * std::clamp(scale, 0.25, 1.0));
    ++stats->looked_up;
    // Refinement moves the seed at most max_shift and the end snaps within
    // `snap`: with no anchor within their sum of the seed, the link would be
    // dropped unsnapped whatever the refinement found, so it is not refined.
    // The same matches (Herz-Jesus-P25, row for row: BENCHMARKS.md, "Look-ups
    // out of reach").
    double unused = 0;
    if (check_reach && dst_grid.Nearest(ToColmapPixel(qx), ToColmapPixel(qy), snap + (r.enabled ? r.max_shift : 0.0),
                                        &unused) < 0) {
      ++stats->out_of_reach;
      continue;
    }
    index.push_back(static_cast<int>(i));
    p.emplace_back(x, y);
    q0.emplace_back(qx, qy);
    cert.push_back(c);
    if (r.affine) jac.push_back(j);
    radius.push_back(snap);
  }
  std::vector<RefinedPoint> refined;
  if (r.enabled) {
    refined = RefinePoints(image_src, image_dst, p, q0, jac, r);
  } else {
    refined.resize(p.size());
    for (size_t k = 0; k < p.size(); ++k) refined[k] = {q0[k].x, q0[k].y, 1.0f, true};
  }
  for (size_t k = 0; k < index.size(); ++k) {
    RefinedPoint q = refined[k];
    float score = cert[k];
    if (q.ok) {
      if (r.enabled) ++stats->refined;
      score *= std::max(q.ncc, 1e-3f);
    } else if (r.keep_unrefined) {
      q = {q0[k].x, q0[k].y, 0.0f, true};
      score *= static_cast<float>(r.unrefined_score_factor);
    } else {
      continue;
    }
    const float x = ToColmapPixel(q.x), y = ToColmapPixel(q.y);
    double snap = 0;
    const int j = dst_grid.Nearest(x, y, radius[k], &snap);
    if (j >= 0) ++stats->snapped;
    if (j < 0 && !o.keep_unsnapped) continue;
    links->push_back({index[k], j, x, y, j >= 0 ? snap : radius[k], score});
  }
}

}  // namespace

void AnchorOptions::Check() const {
  CheckOption(max_keypoints > 0, "Anchors.max_keypoints", max_keypoints, "must be positive");
  CheckOption(quality_level > 0 && quality_level < 1, "Anchors.quality_level", quality_level, "must be in (0, 1)");
  CheckOption(min_distance >= 0, "Anchors.min_distance", min_distance, "must not be negative");
  CheckOption(snap_radius > 0, "Anchors.snap_radius", snap_radius, "must be positive");
  CheckOption(min_certainty == -1 || (min_certainty >= 0 && min_certainty <= 1), "Anchors.min_certainty",
              min_certainty, "must be in [0, 1] (or -1: the model's threshold)");
  RGM_CHECK(block_size >= 3) << "AnchorOptions::block_size must be at least 3";  // not a flag
}

AnchorPoints DetectAnchors(const RefinementImage& image, const AnchorOptions& o) {
  std::vector<cv::Point2f> corners;
  const cv::Mat& grey = image.level(0);
  cv::goodFeaturesToTrack(grey, corners, o.max_keypoints, o.quality_level, o.min_distance, cv::noArray(), o.block_size);
  if (o.subpixel && !corners.empty()) {
    cv::cornerSubPix(grey, corners, cv::Size(2, 2), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 20, 0.01));
  }
  AnchorPoints out;
  out.reserve(corners.size());
  for (const cv::Point2f& c : corners) {
    if (!std::isfinite(c.x) || !std::isfinite(c.y)) continue;
    out.push_back({ToColmapPixel(c.x), ToColmapPixel(c.y)});
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a[1] != b[1] ? a[1] < b[1] : a[0] < b[0]; });
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

void AnchorMatchStats::Add(const AnchorMatchStats& o) {
  looked_up += o.looked_up;
  out_of_reach += o.out_of_reach;
  refined += o.refined;
  snapped += o.snapped;
  matches += o.matches;
}

std::vector<Correspondence> MatchAnchors(const DenseMatch& dense, const AnchorPoints& anchors_a,
                                         const AnchorPoints& anchors_b, const RefinementImage& image_a,
                                         const RefinementImage& image_b, const AnchorOptions& o,
                                         const RefinementOptions& r, AnchorMatchStats* stats) {
  RGM_CHECK(o.min_certainty >= 0) << "--Anchors.min_certainty -1 is resolved to the matcher's threshold before matching";
  AnchorMatchStats local;
  // No reach check where unsnapped ends are kept: every look-up then counts.
  const bool check_reach = !o.keep_unsnapped;
  const double cell = o.snap_radius + (check_reach && r.enabled ? r.max_shift : 0.0);
  const AnchorGrid grid_a(anchors_a, cell), grid_b(anchors_b, cell);
  std::vector<Link> ab, ba;
  LookUp(dense.ab(), anchors_a, anchors_b, grid_b, check_reach, image_a, image_b, o, r, {}, &ab,
         &local);
  // B's anchors that an A -> B link snapped to are not looked up again: the
  // link's backward check already refined that window back into A. Measured
  // on Herz-Jesus-P25 (BENCHMARKS.md): 1.44 M -> 1.32 M
  // refinements, look-up and refinement 18.5 -> 17.2 s, the same
  // reconstruction (AUC@5 92.57 -> 92.56).
  std::vector<char> linked_b(anchors_b.size(), 0);
  for (const Link& l : ab) {
    if (l.b >= 0) linked_b[l.b] = 1;
  }
  LookUp(dense.ba(), anchors_b, anchors_a, grid_a, check_reach, image_b, image_a, o, r, linked_b,
         &ba, &local);
  // Both directions as (anchor of A, anchor of B); closest snaps first.
  struct Candidate {
    int a, b;
    float x1, y1, x2, y2;
    double snap;
    float score;
  };
  std::vector<Candidate> all;
  all.reserve(ab.size() + ba.size());
  for (const Link& l : ab) {
    all.push_back({l.a, l.b, anchors_a[l.a][0], anchors_a[l.a][1], l.b >= 0 ? anchors_b[l.b][0] : l.x,
                   l.b >= 0 ? anchors_b[l.b][1] : l.y, l.snap, l.score});
  }
  for (const Link& l : ba) {
    all.push_back({l.b, l.a, l.b >= 0 ? anchors_a[l.b][0] : l.x, l.b >= 0 ? anchors_a[l.b][1] : l.y,
                   anchors_b[l.a][0], anchors_b[l.a][1], l.snap, l.score});
  }
  std::sort(all.begin(), all.end(), [](const Candidate& u, const Candidate& v) {
    return std::tie(u.snap, v.score, u.a, u.b) < std::tie(v.snap, u.score, v.a, v.b);
  });
  std::vector<char> used_a(anchors_a.size(), 0), used_b(anchors_b.size(), 0);
  std::vector<Correspondence> out;
  for (const Candidate& c : all) {
    if ((c.a >= 0 && used_a[c.a]) || (c.b >= 0 && used_b[c.b])) continue;
    if (c.a >= 0) used_a[c.a] = 1;
    if (c.b >= 0) used_b[c.b] = 1;
    out.push_back({c.x1, c.y1, c.x2, c.y2, c.score});
  }
  local.matches = static_cast<int64_t>(out.size());
  if (stats) stats->Add(local);
  return out;
}

std::string AnchorOptions::Fingerprint() const {
  std::ostringstream out;
  out << "anchors n=" << max_keypoints << " q=" << quality_level << " d=" << min_distance << " b=" << block_size
      << " sub=" << subpixel << " snap=" << snap_radius << " minc=" << min_certainty << " unsnapped=" << keep_unsnapped;
  if (scaled_snap) out << " scaled=1";  // alignment's look-ups set it; first passes never do
  return out.str();
}

}  // namespace rgm
