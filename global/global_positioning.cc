#include "global/global_positioning.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <numeric>
#include <random>
#include <set>
#include <thread>
#include <unordered_map>

#include "global/solve.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/timer.h"

namespace rgm {
namespace {

// ray - s (X - c), the ray a unit world direction.
struct RayResidual {
  explicit RayResidual(const Eigen::Vector3d& ray) : ray(ray) {}
  template <typename T>
  bool operator()(const T* centre, const T* point, const T* scale, T* r) const {
    for (int k = 0; k < 3; ++k) r[k] = T(ray[k]) - scale[0] * (point[k] - centre[k]);
    return true;
  }
  Eigen::Vector3d ray;
};

int64_t Find(std::vector<int64_t>& parent, int64_t x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

}  // namespace

std::vector<GraphTrack> BuildTracks(const ViewGraph& graph, int min_length) {
  // Nodes: every (image, keypoint) of an inlier match.
  std::unordered_map<uint64_t, int64_t> node;
  std::vector<std::pair<int64_t, int>> observation;
  std::vector<int64_t> parent;
  auto id = [&](int64_t image_id, uint32_t point) {
    const uint64_t key = (static_cast<uint64_t>(image_id) << 32) | point;
    auto [it, added] = node.emplace(key, static_cast<int64_t>(parent.size()));
    if (added) {
      parent.push_back(it->second);
      observation.emplace_back(image_id, static_cast<int>(point));
    }
    return it->second;
  };
  for (const ViewGraphEdge& e : graph.edges) {
    for (const auto& m : e.inliers) {
      const int64_t a = Find(parent, id(e.image_id1, m[0]));
      const int64_t b = Find(parent, id(e.image_id2, m[1]));
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  std::map<int64_t, GraphTrack> groups;
  for (int64_t k = 0; k < static_cast<int64_t>(parent.size()); ++k) groups[Find(parent, k)].push_back(observation[k]);
  std::vector<GraphTrack> tracks;
  for (auto& [root, track] : groups) {
    std::sort(track.begin(), track.end());
    bool repeated = false;
    for (size_t k = 1; k < track.size(); ++k) repeated |= track[k].first == track[k - 1].first;
    // A track that meets one image twice joins two different points: no use.
    if (!repeated && static_cast<int>(track.size()) >= min_length) tracks.push_back(std::move(track));
  }
  return tracks;
}

std::map<int64_t, Eigen::Vector3d> PositionFromRays(const std::map<int64_t, Eigen::Matrix3d>& rotations,
                                                    const std::vector<std::vector<RayObservation>>& input,
                                                    const GlobalPositioningOptions& o,
                                                    std::vector<Eigen::Vector3d>* points_out,
                                                    GlobalPositioningReport* report) {
  o.Check();
  Timer timer;
  GlobalPositioningReport local;
  GlobalPositioningReport& rep = report ? *report : local;
  // Images need two tracks to be pinned down; dropping one can shorten
  // tracks below two views, so repeat until nothing changes.
  std::vector<bool> use(input.size(), true);
  std::set<int64_t> excluded;
  for (bool changed = true; changed;) {
    changed = false;
    std::map<int64_t, int> seen;
    for (size_t t = 0; t < input.size(); ++t) {
      if (!use[t]) continue;
      int n = 0;
      for (const RayObservation& r : input[t]) n += rotations.count(r.image_id) && !excluded.count(r.image_id);
      if (n < 2) {
        use[t] = false;
        changed = true;
        continue;
      }
      for (const RayObservation& r : input[t]) {
        if (rotations.count(r.image_id) && !excluded.count(r.image_id)) seen[r.image_id]++;
      }
    }
    for (const auto& [id, R] : rotations) {
      if (!excluded.count(id) && seen[id] < 2) excluded.insert(id), changed = true;
    }
  }

  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> u(-1, 1);
  auto random = [&] { return Eigen::Vector3d(100 * u(rng), 100 * u(rng), 100 * u(rng)); };
  std::map<int64_t, Eigen::Vector3d> centres;
  for (const auto& [id, R] : rotations) {
    if (!excluded.count(id)) centres[id] = random();
  }
  rep.images_unconstrained = static_cast<int>(excluded.size());
  std::vector<Eigen::Vector3d> points(input.size(), Eigen::Vector3d::Zero());
  size_t num_observations = 0;
  for (size_t t = 0; t < input.size(); ++t) num_observations += use[t] ? input[t].size() : 0;
  std::vector<double> scales;
  scales.reserve(num_observations);  // stable addresses for Ceres

  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  ceres::HuberLoss loss(o.loss_scale);
  auto* ordering = new ceres::ParameterBlockOrdering;
  rep.tracks_used = 0;
  rep.observations = 0;
  for (size_t t = 0; t < input.size(); ++t) {
    if (!use[t]) continue;
    points[t] = random();
    ++rep.tracks_used;
    for (const RayObservation& r : input[t]) {
      if (!centres.count(r.image_id)) continue;
      const Eigen::Vector3d ray = rotations.at(r.image_id).transpose() * r.ray.normalized();
      scales.push_back(1.0);
      double* s = &scales.back();
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RayResidual, 3, 3, 3, 1>(new RayResidual(ray)), &loss,
                               centres.at(r.image_id).data(), points[t].data(), s);
      problem.SetParameterLowerBound(s, 0, 1e-5);
      ordering->AddElementToGroup(s, 0);
      ++rep.observations;
    }
    ordering->AddElementToGroup(points[t].data(), 1);
  }
  if (rep.tracks_used == 0) {
    delete ordering;
    return {};
  }
  for (auto& [id, c] : centres) ordering->AddElementToGroup(c.data(), 2);

  ceres::Solver::Options solver;
  solver.linear_solver_ordering.reset(ordering);
  // The scales are eliminated (each meets one residual); the points and
  // centres left form a sparse system (a point meets only its cameras).
  solver.linear_solver_type = ceres::SPARSE_SCHUR;
  if (!ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) &&
      !ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
    solver.linear_solver_type = ceres::ITERATIVE_SCHUR;
    solver.preconditioner_type = ceres::SCHUR_JACOBI;
  }
  solver.max_num_iterations = o.max_num_iterations;
  solver.function_tolerance = o.function_tolerance;
  solver.num_threads = SolverThreads(problem);
  solver.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  rep.final_cost = summary.final_cost;
  rep.iterations = static_cast<int>(summary.iterations.size());
  rep.seconds = timer.ElapsedSeconds();
  if (points_out) *points_out = std::move(points);
  return centres;
}

std::map<int64_t, Eigen::Vector3d> PositionCamerasAndPoints(const ViewGraph& graph,
                                                            const std::map<int64_t, Eigen::Matrix3d>& rotations,
                                                            const GlobalPositioningOptions& o,
                                                            GlobalPositioningReport* report,
                                                            std::vector<GraphTrack>* tracks_out,
                                                            std::vector<Eigen::Vector3d>* points) {
  GlobalPositioningReport local;
  GlobalPositioningReport& rep = report ? *report : local;
  if (tracks_out) tracks_out->clear();
  std::vector<GraphTrack> tracks = BuildTracks(graph, o.min_track_length);
  rep.tracks_built = static_cast<int>(tracks.size());
  // Longest first (ties in a fixed order), kept while one of its images is
  // short of tracks: every image gets its share, long tracks preferred.
  std::vector<size_t> order(tracks.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return tracks[a].size() > tracks[b].size(); });
  std::map<int64_t, int> per_image;
  std::vector<std::vector<RayObservation>> rays;
  for (size_t k : order) {
    const GraphTrack& track = tracks[k];
    bool wanted = false;
    for (const auto& [image_id, point] : track) wanted |= rotations.count(image_id) && per_image[image_id] < o.max_tracks_per_image;
    if (!wanted) continue;
    std::vector<RayObservation> r;
    GraphTrack used;
    for (const auto& [image_id, point] : track) {
      if (!rotations.count(image_id)) continue;
      per_image[image_id]++;
      used.emplace_back(image_id, point);
      const auto it = graph.keypoints.find(image_id);
      RGM_CHECK(it != graph.keypoints.end()) << "view graph without the keypoints of image " << image_id;
      RGM_CHECK(point < static_cast<int>(it->second.size())) << "keypoint index out of range";
      const Camera& camera = graph.cameras.at(graph.images.at(image_id).camera_id);
      const Eigen::Vector2d x = camera.ImageToWorld(Eigen::Vector2d(it->second[point][0], it->second[point][1]));
      r.push_back({image_id, Eigen::Vector3d(x.x(), x.y(), 1.0).normalized()});
    }
    rays.push_back(std::move(r));
    if (tracks_out) tracks_out->push_back(std::move(used));
  }
  return PositionFromRays(rotations, rays, o, points, &rep);
}

void GlobalPositioningOptions::Check() const {
  CheckOption(max_tracks_per_image > 0, "PoseGraph.max_tracks_per_image", max_tracks_per_image, "must be positive");
  RGM_CHECK(min_track_length >= 2 && max_tracks_per_image > 0 && loss_scale > 0 && max_num_iterations > 0)
      << "global positioning: min_track_length >= 2, max_tracks_per_image, loss_scale, max_num_iterations > 0";
}

}  // namespace rgm
