#include "global/global_bundle_adjustment.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <thread>

#include "global/bundle_internal.h"
#include "global/solve.h"
#include "sfm/metrics.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/timer.h"

namespace rgm {
namespace bundle_internal {

// A camera-frame point (x, y, z) to COLMAP pixels, for the models the
// adjustment refines (SupportsModel), as colmap projects them.
template <typename T>
void ProjectToPixel(int model_id, const T* params, const T* p, T* u) {
  const T x = p[0] / p[2], y = p[1] / p[2];
  switch (static_cast<CameraModelId>(model_id)) {
    case CameraModelId::kSimplePinhole:
      u[0] = params[0] * x + params[1], u[1] = params[0] * y + params[2];
      return;
    case CameraModelId::kPinhole:
      u[0] = params[0] * x + params[2], u[1] = params[1] * y + params[3];
      return;
    case CameraModelId::kSimpleRadial: {
      const T d = params[3] * (x * x + y * y);
      u[0] = params[0] * (x + x * d) + params[1], u[1] = params[0] * (y + y * d) + params[2];
      return;
    }
    case CameraModelId::kRadial: {
      const T r2 = x * x + y * y, d = params[3] * r2 + params[4] * r2 * r2;
      u[0] = params[0] * (x + x * d) + params[1], u[1] = params[0] * (y + y * d) + params[2];
      return;
    }
    default: {  // kOpenCV
      const T r2 = x * x + y * y, radial = params[4] * r2 + params[5] * r2 * r2;
      const T dx = x * radial + T(2) * params[6] * x * y + params[7] * (r2 + T(2) * x * x);
      const T dy = y * radial + T(2) * params[7] * x * y + params[6] * (r2 + T(2) * y * y);
      u[0] = params[0] * (x + dx) + params[2], u[1] = params[1] * (y + dy) + params[3];
      return;
    }
  }
}

// The indices of a camera's parameters the adjustment holds: the principal
// point (poorly constrained; colmap's bundle adjuster holds it too by
// default), and for a camera of one image only (rgm's default, one camera
// per image) its distortion too: alone, an image's radial term and focal
// length drift together (a 7-image arc: focal lengths 1.9x the truth with k1
// 1.4-2.4, and colmap triangulated nothing). Herz-Jesus-P8 every 3rd, one
// camera per image: AUC@5 51.9 -> 94.3 (colmap's incremental mapper 79.6).
std::vector<int> HeldIntrinsics(int model_id, int num_params, bool one_image, bool free_principal_point) {
  const CameraParamLayout l = ParamLayoutOf(model_id);
  std::vector<int> held;
  if (one_image || !free_principal_point) held = {l.cx, l.cy};
  if (one_image) {
    for (int k = l.extra; k < num_params; ++k) held.push_back(k);
  }
  return held;
}

// Projected pixel - observed pixel; no value for a point behind the camera,
// so that Ceres turns down a step that puts one there (the adjustment starts
// with every point in front: positioned points whose rays miss them are
// filtered first, triangulated ones are in front). A projection through the
// centre fits as well behind the camera as in front of it: without this,
// the adjustment of one database of the 100-image scaling collection (its
// focal length starting at 1.9x the truth) went from a median error of 3.0
// px to every observation over 12 px or behind its camera, and colmap
// triangulated a complete-looking wrong model from those poses (100 of 100
// images, AUC@5 0.0; with the check 97.8).
template <int kParams>
struct ReprojectionResidual {
  ReprojectionResidual(int model_id, const Eigen::Vector2d& observed) : model_id(model_id), observed(observed) {}
  template <typename T>
  bool operator()(const T* rotation, const T* centre, const T* point, const T* params, T* r) const {
    const T d[3] = {point[0] - centre[0], point[1] - centre[1], point[2] - centre[2]};
    T p[3], u[2];
    ceres::AngleAxisRotatePoint(rotation, d, p);
    if (!(p[2] > T(0))) return false;
    ProjectToPixel(model_id, params, p, u);
    r[0] = u[0] - T(observed.x());
    r[1] = u[1] - T(observed.y());
    return true;
  }
  int model_id;
  Eigen::Vector2d observed;
};

ceres::CostFunction* MakeResidual(int model_id, const Eigen::Vector2d& observed) {
  switch (CameraModelById(model_id).num_params) {
    case 3: return new ceres::AutoDiffCostFunction<ReprojectionResidual<3>, 2, 3, 3, 3, 3>(new ReprojectionResidual<3>(model_id, observed));
    case 4: return new ceres::AutoDiffCostFunction<ReprojectionResidual<4>, 2, 3, 3, 3, 4>(new ReprojectionResidual<4>(model_id, observed));
    case 5: return new ceres::AutoDiffCostFunction<ReprojectionResidual<5>, 2, 3, 3, 3, 5>(new ReprojectionResidual<5>(model_id, observed));
    default: return new ceres::AutoDiffCostFunction<ReprojectionResidual<8>, 2, 3, 3, 3, 8>(new ReprojectionResidual<8>(model_id, observed));
  }
}

uint64_t Key(int64_t image_id, int point) { return (static_cast<uint64_t>(image_id) << 32) | static_cast<uint32_t>(point); }

// The reprojection error in pixels (infinite behind the camera).
double ReprojectionError(const Parameters& P, int64_t image_id, int point, const Eigen::Vector3d& X) {
  const Eigen::Vector3d& aa = P.angle_axis.at(image_id);
  const Eigen::Vector3d d = X - P.centre.at(image_id);
  Eigen::Vector3d p;
  ceres::AngleAxisRotatePoint(aa.data(), d.data(), p.data());
  if (p.z() <= 1e-9 * d.norm()) return std::numeric_limits<double>::infinity();
  const int64_t camera_id = P.camera_of.at(image_id);
  Eigen::Vector2d u;
  ProjectToPixel(P.model_of.at(camera_id), P.intrinsics.at(camera_id).data(), p.data(), u.data());
  return (u - P.observed.at(Key(image_id, point))).norm();
}

// Drops the observations over `max_error` px and the tracks left under
// `min_length`; returns the observations dropped.
int FilterByReprojection(const Parameters& P, double max_error, int min_length, std::vector<BundleTrack>* tracks) {
  int dropped = 0;
  std::vector<BundleTrack> kept;
  kept.reserve(tracks->size());
  for (BundleTrack& t : *tracks) {
    GraphTrack obs;
    for (const auto& [image_id, point] : t.observations) {
      if (ReprojectionError(P, image_id, point, t.point) <= max_error) obs.emplace_back(image_id, point);
    }
    dropped += static_cast<int>(t.observations.size() - obs.size());
    if (static_cast<int>(obs.size()) < min_length) continue;
    t.observations = std::move(obs);
    kept.push_back(std::move(t));
  }
  *tracks = std::move(kept);
  return dropped;
}

double MedianError(const Parameters& P, const std::vector<BundleTrack>& tracks) {
  std::vector<double> e;
  for (const BundleTrack& t : tracks) {
    for (const auto& [image_id, point] : t.observations) e.push_back(ReprojectionError(P, image_id, point, t.point));
  }
  return e.empty() ? 0.0 : Median(e);
}

// (bundle_internal.h)
void Solve(const GlobalBundleOptions& o, bool full, bool triangulated, Parameters* P, std::vector<BundleTrack>* tracks,
           const std::set<int64_t>& free_principal_points) {
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  ceres::HuberLoss loss(o.loss_scale_px);
  auto* ordering = new ceres::ParameterBlockOrdering;
  std::set<int64_t> images, cameras;
  for (BundleTrack& t : *tracks) {
    for (const auto& [image_id, point] : t.observations) {
      const int64_t camera_id = P->camera_of.at(image_id);
      problem.AddResidualBlock(MakeResidual(P->model_of.at(camera_id), P->observed.at(Key(image_id, point))), &loss,
                               P->angle_axis.at(image_id).data(), P->centre.at(image_id).data(), t.point.data(),
                               P->intrinsics.at(camera_id).data());
      images.insert(image_id);
      cameras.insert(camera_id);
    }
    ordering->AddElementToGroup(t.point.data(), 0);
  }
  if (images.empty()) {
    delete ordering;
    return;
  }
  for (int64_t id : images) {
    ordering->AddElementToGroup(P->angle_axis.at(id).data(), 1);
    ordering->AddElementToGroup(P->centre.at(id).data(), 1);
    if (!full) problem.SetParameterBlockConstant(P->angle_axis.at(id).data());
  }
  std::map<int64_t, int> images_of;
  for (int64_t id : images) ++images_of[P->camera_of.at(id)];
  for (int64_t id : cameras) {
    double* params = P->intrinsics.at(id).data();
    ordering->AddElementToGroup(params, 1);
    if (!full || !o.refine_intrinsics) {
      problem.SetParameterBlockConstant(params);
    } else {
      const int size = static_cast<int>(P->intrinsics.at(id).size());
      problem.SetManifold(params, new ceres::SubsetManifold(
                                      size, HeldIntrinsics(P->model_of.at(id), size, images_of[id] < 2,
                                                           free_principal_points.count(id) > 0)));
    }
  }
  // The gauge: the first image's centre held, and its rotation in the full
  // stage (the held rotations fix it in the first); the scale is left to the
  // damping. Holding one coordinate of the camera farthest from the first
  // instead would stop the dense Cholesky failures, but it doubled the
  // adjustment's time on the 100-image scaling collection (focal length
  // starting at 1.9x the truth) and lowered its AUC@5 by 0.4.
  const int64_t first = *images.begin();
  problem.SetParameterBlockConstant(P->centre.at(first).data());
  if (full) problem.SetParameterBlockConstant(P->angle_axis.at(first).data());
  ceres::Solver::Options so;
  so.linear_solver_ordering.reset(ordering);
  // Points eliminated; the cameras' system left is small for a few hundred
  // images, where a dense factorisation is fastest.
  so.linear_solver_type = images.size() <= 200 ? ceres::DENSE_SCHUR : ceres::SPARSE_SCHUR;
  so.max_num_iterations = o.max_num_iterations;
  so.function_tolerance = triangulated ? o.triangulated_function_tolerance : o.function_tolerance;
  // A principal point moves along a shallow valley (with the rotations): the
  // first steps change the cost by less than the rounds' tolerance.
  if (!free_principal_points.empty()) so.function_tolerance = std::min(so.function_tolerance, o.principal_point_function_tolerance);
  so.num_threads = SolverThreads(problem);
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
}

// Largest angle between two of a track's rays to its point, degrees.
double TriangulationAngleDeg(const Parameters& P, const BundleTrack& t) {
  double best = 0;
  for (size_t a = 0; a < t.observations.size(); ++a) {
    const Eigen::Vector3d ra = t.point - P.centre.at(t.observations[a].first);
    for (size_t b = a + 1; b < t.observations.size(); ++b) {
      best = std::max(best, AngleBetweenDeg(ra, t.point - P.centre.at(t.observations[b].first)));
    }
  }
  return best;
}

}  // namespace bundle_internal

using namespace bundle_internal;

void GlobalBundleOptions::Check() const {
  CheckOption(rounds >= 1, "PoseGraph.bundle_rounds", rounds, "must be at least 1");
  CheckOption(loss_scale_px > 0, "PoseGraph.bundle_loss_scale_px", loss_scale_px, "must be positive");
  CheckOption(max_reprojection_error_px > 0, "PoseGraph.bundle_max_reprojection_error_px", max_reprojection_error_px,
              "must be positive");
  CheckOption(max_angle_error_deg > 0, "PoseGraph.bundle_max_angle_error_deg", max_angle_error_deg, "must be positive");
  CheckOption(principal_point_max_sigma_deg >= 0, "PoseGraph.principal_point_max_sigma_deg",
              principal_point_max_sigma_deg, "must be 0 (always held) or positive");
  CheckOption(principal_point_min_shift_deg >= 0, "PoseGraph.principal_point_min_shift_deg",
              principal_point_min_shift_deg, "must not be negative");
  CheckOption(principal_point_max_shift_deg > principal_point_min_shift_deg, "PoseGraph.principal_point_max_shift_deg",
              principal_point_max_shift_deg, "must be above --PoseGraph.principal_point_min_shift_deg");
  RGM_CHECK(principal_point_function_tolerance > 0) << "global bundle adjustment: principal_point_function_tolerance > 0";
  RGM_CHECK(min_triangulation_angle_deg >= 0 && min_track_length >= 2 && max_num_iterations > 0)
      << "global bundle adjustment: min_triangulation_angle_deg >= 0, min_track_length >= 2, max_num_iterations > 0";
}

bool SupportsCameraModels(const std::map<int64_t, Camera>& cameras) {
  for (const auto& [id, camera] : cameras) {
    switch (static_cast<CameraModelId>(camera.model_id)) {
      case CameraModelId::kSimplePinhole: case CameraModelId::kPinhole: case CameraModelId::kSimpleRadial:
      case CameraModelId::kRadial: case CameraModelId::kOpenCV: break;
      default: return false;
    }
  }
  return true;
}

GlobalBundleReport AdjustGlobally(const GlobalBundleOptions& o, bool positioned, BundleProblem* problem) {
  o.Check();
  RGM_CHECK(SupportsCameraModels(problem->cameras)) << "global bundle adjustment: a camera model it does not handle";
  Timer timer;
  GlobalBundleReport rep;
  BundleProblem& B = *problem;
  Parameters P;
  for (const auto& [id, c] : B.centres) {
    Eigen::Vector3d aa;
    const Eigen::Matrix3d R = B.rotations.at(id);
    ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(R.data()), aa.data());
    P.angle_axis[id] = aa;
    P.centre[id] = c;
    const int64_t camera_id = AlikeCameraOf(o.shared_intrinsics, B.camera_of.at(id));
    P.camera_of[id] = camera_id;
    P.intrinsics[camera_id] = B.cameras.at(camera_id).params;
    P.model_of[camera_id] = B.cameras.at(camera_id).model_id;
  }
  // Observations of posed images only; of freshly positioned points, those
  // whose ray misses the point by more than the angle go first (GLOMAP's
  // filter after positioning).
  std::vector<BundleTrack> kept;
  rep.tracks_in = static_cast<int>(B.tracks.size());
  for (BundleTrack& t : B.tracks) {
    GraphTrack obs;
    for (const auto& [image_id, point] : t.observations) {
      if (!P.centre.count(image_id)) continue;
      ++rep.observations_in;
      const Camera& camera = B.cameras.at(P.camera_of.at(image_id));
      const Eigen::Vector2d& pixel = B.pixels.at(image_id).at(point);
      const Eigen::Vector2d n = camera.ImageToWorld(pixel);
      P.observed[Key(image_id, point)] = pixel;
      const Eigen::Vector3d ray = B.rotations.at(image_id).transpose() * Eigen::Vector3d(n.x(), n.y(), 1.0);
      if (positioned && AngleBetweenDeg(ray, t.point - P.centre.at(image_id)) > o.max_angle_error_deg) {
        ++rep.observations_angle_filtered;
        continue;
      }
      obs.emplace_back(image_id, point);
    }
    if (static_cast<int>(obs.size()) < o.min_track_length) continue;
    t.observations = std::move(obs);
    kept.push_back(std::move(t));
  }
  B.tracks = std::move(kept);
  rep.median_error_px_before = MedianError(P, B.tracks);
  // Principal points an earlier adjustment of the run decided to refine are
  // refined in every round; the others stay until DecidePrincipalPoints.
  std::set<int64_t> free_principal_points;
  std::map<int64_t, Eigen::Vector2d> principal_point_at_start;
  for (const auto& [camera_id, refine] : o.principal_point_decided) {
    if (refine && P.intrinsics.count(camera_id)) {
      free_principal_points.insert(camera_id);
      principal_point_at_start[camera_id] = PrincipalPointOf(P, camera_id);
    }
  }
  for (int round = 0; round < o.rounds; ++round) {
    Solve(o, false, !positioned, &P, &B.tracks);  // positions first, rotations held: the full solve then converges in fewer steps
    Solve(o, true, !positioned, &P, &B.tracks, free_principal_points);
    rep.rounds = round + 1;
    size_t observations = 0;
    for (const BundleTrack& t : B.tracks) observations += t.observations.size();
    const double threshold = o.max_reprojection_error_px * std::max(3 - round, 1);
    const int dropped = FilterByReprojection(P, threshold, o.min_track_length, &B.tracks);
    rep.observations_reprojection_filtered += dropped;
    LOG_INFO << "  bundle round " << round + 1 << ": " << B.tracks.size() << " tracks; " << dropped
             << " observations over " << threshold << " px dropped; median error " << MedianError(P, B.tracks) << " px";
    if (dropped < 1e-3 * observations) break;  // settled: a further round would change little (GLOMAP's rule)
  }
  LogPrincipalPointsRefinedInRounds(P, principal_point_at_start);
  if (o.refine_intrinsics && o.principal_point_max_sigma_deg > 0) {
    DecidePrincipalPoints(o, free_principal_points, &P, &B.tracks, &rep);
  }
  NotePrincipalPoints(o, P, &rep);
  rep.observations_reprojection_filtered +=
      FilterByReprojection(P, o.max_reprojection_error_px, o.min_track_length, &B.tracks);
  const size_t before_angle = B.tracks.size();
  B.tracks.erase(std::remove_if(B.tracks.begin(), B.tracks.end(),
                                [&](const BundleTrack& t) {
                                  return TriangulationAngleDeg(P, t) < o.min_triangulation_angle_deg;
                                }),
                 B.tracks.end());
  rep.tracks_angle_filtered = static_cast<int>(before_angle - B.tracks.size());
  rep.tracks_kept = static_cast<int>(B.tracks.size());
  for (const BundleTrack& t : B.tracks) rep.observations_kept += static_cast<int>(t.observations.size());
  rep.median_error_px_after = MedianError(P, B.tracks);

  for (auto& [id, c] : B.centres) {
    Eigen::Matrix3d R;
    ceres::AngleAxisToRotationMatrix(P.angle_axis.at(id).data(), ceres::ColumnMajorAdapter3x3(R.data()));
    B.rotations.at(id) = R;
    c = P.centre.at(id);
  }
  if (o.refine_intrinsics) {
    for (auto& [camera_id, camera] : B.cameras) {
      const auto it = P.intrinsics.find(AlikeCameraOf(o.shared_intrinsics, camera_id));
      if (it != P.intrinsics.end()) camera.params = it->second;
    }
  }
  rep.seconds = timer.ElapsedSeconds();
  return rep;
}

GlobalBundleReport AdjustGlobally(const GlobalBundleOptions& o, std::vector<BundleTrack>* tracks,
                                  std::map<int64_t, Eigen::Matrix3d>* rotations,
                                  std::map<int64_t, Eigen::Vector3d>* centres, ViewGraph* graph) {
  BundleProblem B;
  B.rotations = *rotations;
  B.centres = *centres;
  B.cameras = graph->cameras;
  for (const auto& [id, c] : *centres) {
    B.camera_of[id] = graph->images.at(id).camera_id;
    std::vector<Eigen::Vector2d>& px = B.pixels[id];
    for (const auto& k : graph->keypoints.at(id)) px.emplace_back(k[0], k[1]);
  }
  B.tracks = std::move(*tracks);
  const GlobalBundleReport rep = AdjustGlobally(o, true, &B);
  *rotations = std::move(B.rotations);
  *centres = std::move(B.centres);
  graph->cameras = std::move(B.cameras);
  *tracks = std::move(B.tracks);
  return rep;
}

GlobalBundleReport AdjustModel(const GlobalBundleOptions& o, Model* model) {
  BundleProblem B;
  B.cameras = model->cameras;
  std::map<int64_t, size_t> track_of;  // point3D_id -> index in B.tracks
  std::map<int64_t, ModelPoint> original;
  for (const ModelPoint& p : model->points) {
    track_of[p.point3D_id] = B.tracks.size();
    B.tracks.push_back({{}, p.xyz, p.point3D_id});
    original[p.point3D_id] = p;
  }
  for (const auto& [id, im] : model->images) {
    B.rotations[id] = im.R();
    B.centres[id] = im.Center();
    B.camera_of[id] = im.camera_id;
    B.pixels[id] = im.points2D;
    for (size_t k = 0; k < im.point3D_ids.size(); ++k) {
      const auto it = track_of.find(im.point3D_ids[k]);
      if (it != track_of.end()) B.tracks[it->second].observations.emplace_back(id, static_cast<int>(k));
    }
  }
  GlobalBundleOptions options = o;
  options.min_track_length = std::min(o.min_track_length, 2);  // the model's own two-view points stay
  const GlobalBundleReport rep = AdjustGlobally(options, false, &B);
  model->cameras = B.cameras;
  Model& m = *model;
  m.points.clear();
  for (auto& [id, im] : m.images) {
    const Eigen::Quaterniond q(B.rotations.at(id));
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = -B.rotations.at(id) * B.centres.at(id);
    std::fill(im.point3D_ids.begin(), im.point3D_ids.end(), -1);
    im.num_points3D = 0;
  }
  for (const BundleTrack& t : B.tracks) {
    ModelPoint p = original.at(t.id);
    p.xyz = t.point;
    p.track.clear();
    double error = 0;
    for (const auto& [image_id, k] : t.observations) {
      ModelImage& im = m.images.at(image_id);
      im.point3D_ids[k] = p.point3D_id;
      ++im.num_points3D;
      p.track.emplace_back(image_id, k);
      const Eigen::Vector3d x = im.R() * t.point + im.tvec;
      error += (m.cameras.at(im.camera_id).WorldToImage(x.head<2>() / x.z()) - im.points2D[k]).norm();
    }
    p.track_length = static_cast<int64_t>(t.observations.size());
    p.error = error / std::max<int64_t>(1, p.track_length);
    m.points.push_back(p);
  }
  return rep;
}

}  // namespace rgm
