#include "global/view_graph.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <functional>
#include <cmath>
#include <numeric>
#include <set>
#include <tuple>

#include "sfm/metrics.h"
#include "sfm/relative_pose.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

// 0 for an essential matrix, up to 1: (s1 - s2) / s1 of K^T F K.
double EssentialDefect(const Eigen::Matrix3d& F, double f, double cx, double cy) {
  Eigen::Matrix3d K;
  K << f, 0, cx, 0, f, cy, 0, 0, 1;
  const Eigen::Vector3d s = Eigen::JacobiSVD<Eigen::Matrix3d>(K.transpose() * F * K).singularValues();
  return s[0] > 0 ? (s[0] - s[1]) / s[0] : 1.0;
}

bool UsableConfig(int config) {
  return config == kCalibrated || config == kUncalibrated || config == kPlanar || config == kPanoramic ||
         config == kPlanarOrPanoramic;
}

}  // namespace

double SelfCalibrateFocal(const std::vector<Eigen::Matrix3d>& Fs, const std::vector<double>& weights, double cx,
                          double cy, double min_focal, double max_focal) {
  if (Fs.size() < 3) return 0.0;
  // Robust mean defect: each F's defect is capped, so a few wrong F's do not
  // pull the minimum.
  auto cost = [&](double log_f) {
    const double f = std::exp(log_f);
    double c = 0, w = 0;
    for (size_t i = 0; i < Fs.size(); ++i) {
      c += weights[i] * std::min(EssentialDefect(Fs[i], f, cx, cy), 0.3);
      w += weights[i];
    }
    return c / w;
  };
  const double lo = std::log(min_focal), hi = std::log(max_focal);
  const int steps = 400;
  double best = lo, best_cost = 1e300;
  for (int k = 0; k <= steps; ++k) {
    const double x = lo + (hi - lo) * k / steps;
    const double c = cost(x);
    if (c < best_cost) {
      best_cost = c;
      best = x;
    }
  }
  // Golden-section search in the grid cell around the best sample.
  const double step = (hi - lo) / steps;
  double a = best - step, b = best + step;
  const double g = (std::sqrt(5.0) - 1) / 2;
  double x1 = b - g * (b - a), x2 = a + g * (b - a), f1 = cost(x1), f2 = cost(x2);
  for (int it = 0; it < 60; ++it) {
    if (f1 < f2) {
      b = x2, x2 = x1, f2 = f1, x1 = b - g * (b - a), f1 = cost(x1);
    } else {
      a = x1, x1 = x2, f1 = f2, x2 = a + g * (b - a), f2 = cost(x2);
    }
  }
  return std::exp(0.5 * (a + b));
}

namespace {

// A verified pair of the database with a usable configuration.
struct GeometryPair {
  int64_t id1, id2;
  TwoViewGeometry geometry;
};

// Cameras without a prior focal length: a start from the fundamental
// matrices of the pairs that see the camera on both sides, then the joint
// refinement from every pair's inliers (the pairs that disagree with it
// dropped from `pairs`).
void SelfCalibrate(const std::function<const Keypoints&(int64_t)>& kp, const ViewGraphOptions& o, ViewGraph* graph,
                   std::vector<GeometryPair>* pairs, ViewGraphReport* rep) {
  // Cameras without a prior that look alike (the same model, size,
  // principal point and database focal length: COLMAP's camera per image of
  // one body without EXIF) share the start, from the fundamental matrices of
  // the pairs between any of them. A camera of one image has no pair of its
  // own, and the joint refinement alone does not move it where the pairs
  // barely pin the focal length: a rendered 24-view street of facades, one
  // camera per image, kept the database's 1229 px against the true 819 and
  // gave a model 7 deg off in rotation (AUC@5 0.9; started at 580 or 819 px,
  // 93.0-93.2).
  std::map<int64_t, double> database_focal;
  std::map<std::tuple<int, int64_t, int64_t, double, double, double>, std::set<int64_t>> alike;
  for (auto& [camera_id, camera] : graph->cameras) {
    if (camera.prior_focal_length) continue;
    database_focal[camera_id] = camera.MeanFocalLength();
    const Eigen::Matrix3d K = camera.CalibrationMatrix();
    // Not shared: the camera's id in the key's last place makes each a group of one.
    const double last = o.share_alike_cameras ? camera.MeanFocalLength() : -static_cast<double>(camera_id);
    alike[{camera.model_id, camera.width, camera.height, K(0, 2), K(1, 2), last}].insert(camera_id);
  }
  for (const auto& [key, members] : alike) {
    std::vector<Eigen::Matrix3d> Fs;
    std::vector<double> w;
    for (const GeometryPair& p : *pairs) {
      if (p.geometry.config != kUncalibrated) continue;
      if (!members.count(graph->images.at(p.id1).camera_id) || !members.count(graph->images.at(p.id2).camera_id)) {
        continue;
      }
      Fs.push_back(p.geometry.F);
      w.push_back(std::sqrt(static_cast<double>(p.geometry.inlier_matches.size())));
    }
    const Camera& first = graph->cameras.at(*members.begin());
    const Eigen::Matrix3d K = first.CalibrationMatrix();
    const double size = std::max(first.width, first.height);
    const double f = SelfCalibrateFocal(Fs, w, K(0, 2), K(1, 2), 0.3 * size, 5.0 * size);
    if (f > 0) {
      for (const int64_t camera_id : members) graph->cameras.at(camera_id).SetFocalLength(f);
    }
    if (members.size() > 1) {
      for (const int64_t camera_id : members) graph->alike_cameras[camera_id] = *members.begin();
    }
  }
  if (o.refine_calibration && !database_focal.empty()) {
    std::vector<CalibrationPair> calibration_pairs;
    std::vector<size_t> used;
    for (size_t k = 0; k < pairs->size(); ++k) {
      const GeometryPair& p = (*pairs)[k];
      if (p.geometry.config != kUncalibrated && p.geometry.config != kCalibrated) continue;
      CalibrationPair c;
      // Look-alike cameras as their group's first: one focal length.
      c.camera_id1 = AlikeCameraOf(graph->alike_cameras, graph->images.at(p.id1).camera_id);
      c.camera_id2 = AlikeCameraOf(graph->alike_cameras, graph->images.at(p.id2).camera_id);
      const Keypoints& k1 = kp(p.id1);
      const Keypoints& k2 = kp(p.id2);
      for (const auto& m : p.geometry.inlier_matches) {
        c.points1.emplace_back(k1[m[0]][0], k1[m[0]][1]);
        c.points2.emplace_back(k2[m[1]][0], k2[m[1]][1]);
      }
      calibration_pairs.push_back(std::move(c));
      used.push_back(k);
    }
    rep->calibration = CalibrateViewGraph(calibration_pairs, &graph->cameras, o.calibration, database_focal);
    for (const auto& [camera_id, first] : graph->alike_cameras) {
      graph->cameras.at(camera_id).SetFocalLength(graph->cameras.at(first).MeanFocalLength());
    }
    std::vector<GeometryPair> kept;
    std::set<size_t> rejected;
    for (size_t q = 0; q < used.size(); ++q) {
      if (!rep->calibration.pair_ok[q]) rejected.insert(used[q]);
    }
    for (size_t k = 0; k < pairs->size(); ++k) {
      if (!rejected.count(k)) kept.push_back(std::move((*pairs)[k]));
    }
    rep->edges_calibration = static_cast<int>(rejected.size());
    *pairs = std::move(kept);
  }
  for (const auto& [camera_id, f] : database_focal) {
    const double now = graph->cameras.at(camera_id).MeanFocalLength();
    if (now != f) rep->self_calibrated[camera_id] = {f, now};
  }
}

}  // namespace

ViewGraph ReadViewGraph(const Database& db, const ViewGraphOptions& o, ViewGraphReport* report) {
  o.Check();
  ViewGraphReport local;
  ViewGraphReport& rep = report ? *report : local;
  ViewGraph graph;
  for (const Image& im : db.ReadAllImages()) graph.images[im.image_id] = im;
  for (const Camera& c : db.ReadAllCameras()) graph.cameras[c.camera_id] = c;

  std::vector<GeometryPair> pairs;
  for (const auto& [id1, id2] : db.ReadTwoViewGeometryPairs()) {
    TwoViewGeometry g = db.ReadTwoViewGeometry(id1, id2);
    if (g.inlier_matches.empty()) continue;
    ++rep.pairs_read;
    if (static_cast<int>(g.inlier_matches.size()) < o.min_num_inliers) {
      ++rep.edges_few_inliers;
      continue;
    }
    if (!UsableConfig(g.config)) {
      ++rep.edges_no_pose;
      continue;
    }
    pairs.push_back({id1, id2, std::move(g)});
  }

  std::map<int64_t, Keypoints> keypoints;
  auto kp = [&](int64_t id) -> const Keypoints& {
    auto it = keypoints.find(id);
    if (it == keypoints.end()) it = keypoints.emplace(id, db.ReadKeypoints(id)).first;
    return it->second;
  };

  if (o.self_calibrate) SelfCalibrate(kp, o, &graph, &pairs, &rep);

  for (GeometryPair& p : pairs) {
    const Camera& c1 = graph.cameras.at(graph.images.at(p.id1).camera_id);
    const Camera& c2 = graph.cameras.at(graph.images.at(p.id2).camera_id);
    std::vector<Eigen::Vector2d> x1, x2;
    NormalisedInliers(c1, kp(p.id1), c2, kp(p.id2), p.geometry.inlier_matches, &x1, &x2);
    RelativePoseResult pose;
    const bool rotation_only = p.geometry.config == kPanoramic;
    if (o.reestimate_essential && !rotation_only) {
      const double threshold = o.essential_max_error / (0.5 * (c1.MeanFocalLength() + c2.MeanFocalLength()));
      pose = EstimateRelativePose(x1, x2, threshold, 0.9999, 10000, true);
    }
    if (!pose.success) pose = RelativePoseFromGeometry(c1, c2, p.geometry, x1, x2);
    if (!pose.success || pose.num_in_front < o.min_num_inliers / 2) {
      ++rep.edges_no_pose;
      continue;
    }
    ViewGraphEdge e;
    e.image_id1 = p.id1;
    e.image_id2 = p.id2;
    e.R = pose.R;
    e.t = pose.config == kPanoramic ? Eigen::Vector3d::Zero() : pose.t;
    e.num_inliers = static_cast<int>(p.geometry.inlier_matches.size());
    e.config = pose.config;
    e.inliers = std::move(p.geometry.inlier_matches);
    graph.edges.push_back(std::move(e));
  }
  graph.keypoints = std::move(keypoints);
  return graph;
}

int FilterByTriangles(ViewGraph* graph, double max_error_deg, std::vector<ViewGraphEdge>* dropped) {
  auto& edges = graph->edges;
  std::map<std::pair<int64_t, int64_t>, int> index;
  std::map<int64_t, std::set<int64_t>> adjacent;
  for (size_t k = 0; k < edges.size(); ++k) {
    index[{edges[k].image_id1, edges[k].image_id2}] = static_cast<int>(k);
    adjacent[edges[k].image_id1].insert(edges[k].image_id2);
    adjacent[edges[k].image_id2].insert(edges[k].image_id1);
  }
  // Every triangle i < j < l once, with its consistency.
  struct Triangle {
    std::array<int, 3> edges;
    bool ok;
  };
  std::vector<Triangle> triangles;
  for (size_t k = 0; k < edges.size(); ++k) {
    const int64_t i = edges[k].image_id1, j = edges[k].image_id2;
    for (int64_t l : adjacent[j]) {
      if (l <= j || !adjacent[i].count(l)) continue;
      const int jl = index.at({j, l}), il = index.at({i, l});
      // R_jl R_ij should equal R_il.
      const Eigen::Matrix3d cycle = edges[il].R.transpose() * edges[jl].R * edges[k].R;
      triangles.push_back({{static_cast<int>(k), jl, il}, RotationAngleDeg(cycle) <= max_error_deg});
    }
  }
  // An inconsistent triangle blames all three edges, so one outlier makes
  // its good neighbours look bad too. Edges go one at a time, the most
  // contradicted first (ties: more inconsistent triangles, then fewer
  // inliers), and the triangles of a dropped edge stop counting for the
  // other two: once an outlier is gone its neighbours recover. Dropping every
  // edge over a share at once, in rounds, also took the strong edge of an
  // image whose only other edge was wrong (their one triangle blamed both),
  // and the image fell out of the model (a 4-image fountain: AUC@5 47.3
  // against 92.4 one edge at a time; BENCHMARKS.md, the triangle filter).
  std::vector<int> good(edges.size(), 0), bad(edges.size(), 0);
  std::vector<std::vector<int>> triangles_of(edges.size());
  for (size_t t = 0; t < triangles.size(); ++t) {
    for (const int e : triangles[t].edges) {
      (triangles[t].ok ? good : bad)[e]++;
      triangles_of[e].push_back(static_cast<int>(t));
    }
  }
  std::vector<bool> removed(edges.size(), false), counted(triangles.size(), true);
  const auto more_contradicted = [&](size_t a, size_t b) {  // bad shares compared exactly: bad_a / n_a vs bad_b / n_b
    const int64_t lhs = int64_t{bad[a]} * (good[b] + bad[b]), rhs = int64_t{bad[b]} * (good[a] + bad[a]);
    if (lhs != rhs) return lhs > rhs;
    if (bad[a] != bad[b]) return bad[a] > bad[b];
    return edges[a].num_inliers < edges[b].num_inliers;
  };
  for (;;) {
    int worst = -1;
    for (size_t k = 0; k < edges.size(); ++k) {
      if (removed[k] || 2 * bad[k] <= good[k] + bad[k]) continue;  // contradicted by at most half
      if (worst < 0 || more_contradicted(k, static_cast<size_t>(worst))) worst = static_cast<int>(k);
    }
    if (worst < 0) break;
    removed[worst] = true;
    for (const int t : triangles_of[worst]) {
      if (!counted[t]) continue;
      counted[t] = false;
      for (const int e : triangles[t].edges) (triangles[t].ok ? good : bad)[e]--;
    }
  }
  if (dropped) {
    for (size_t k = 0; k < edges.size(); ++k) {
      if (removed[k]) dropped->push_back(std::move(edges[k]));
    }
  }
  return KeepEdges(&edges, [&](size_t k) { return !removed[k]; });
}

int KeepEdges(std::vector<ViewGraphEdge>* edges, const std::function<bool(size_t k)>& keep) {
  // Edge k is read before anything moves onto it: moves only go to places below k.
  size_t out = 0;
  for (size_t k = 0; k < edges->size(); ++k) {
    if (!keep(k)) continue;
    if (out != k) (*edges)[out] = std::move((*edges)[k]);
    ++out;
  }
  const int dropped = static_cast<int>(edges->size() - out);
  edges->resize(out);
  return dropped;
}

int KeepLargestComponent(ViewGraph* graph, bool translation_only) {
  std::map<int64_t, int64_t> parent;
  for (const auto& [id, im] : graph->images) parent[id] = id;
  std::function<int64_t(int64_t)> find = [&](int64_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const auto& e : graph->edges) {
    if (translation_only && !e.HasTranslation()) continue;
    parent[find(e.image_id1)] = find(e.image_id2);
  }
  std::map<int64_t, int> size;
  for (const auto& [id, p] : parent) size[find(id)]++;
  int64_t root = -1;
  int best = 0;
  for (const auto& [r, n] : size) {
    if (n > best) best = n, root = r;
  }
  const int before = static_cast<int>(graph->images.size());
  for (auto it = graph->images.begin(); it != graph->images.end();) {
    it = find(it->first) == root ? std::next(it) : graph->images.erase(it);
  }
  KeepEdges(&graph->edges, [&](size_t k) {
    const ViewGraphEdge& e = graph->edges[k];
    return graph->images.count(e.image_id1) && graph->images.count(e.image_id2);
  });
  return before - static_cast<int>(graph->images.size());
}

void ViewGraphOptions::Check() const {
  CheckOption(min_num_inliers >= 5, "PoseGraph.min_num_inliers", min_num_inliers,
              "must be at least 5 (an essential matrix needs 5)");
  CheckOption(max_cycle_error_deg > 0, "PoseGraph.max_cycle_error_deg", max_cycle_error_deg, "must be positive");
  RGM_CHECK(essential_max_error > 0) << "view graph: essential_max_error must be positive";
  calibration.Check();
}

}  // namespace rgm
