#include "sfm/model_carry.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <cmath>
#include <unordered_map>

#include "util/point_grid.h"

namespace rgm {

Model CarryOntoKeypoints(const Model& model, const std::map<int64_t, Keypoints>& keypoints, double max_shift_px,
                         CarryStats* stats) {
  CarryStats s;
  Model out;
  out.cameras = model.cameras;
  // point3D id -> its new observations
  std::unordered_map<int64_t, std::vector<std::pair<int64_t, int>>> tracks;
  std::map<int64_t, std::vector<double>> shifts;  // per image, per keypoint: the carried observation's move
  for (const auto& [image_id, image] : model.images) {
    ModelImage carried = image;
    const auto found = keypoints.find(image_id);
    const Keypoints empty;
    const Keypoints& kps = found == keypoints.end() ? empty : found->second;
    carried.points2D.clear();
    for (const auto& k : kps) carried.points2D.emplace_back(k[0], k[1]);
    carried.point3D_ids.assign(kps.size(), -1);
    // Each new keypoint to the nearest old observation that chose it.
    std::vector<double> claimed(kps.size(), std::numeric_limits<double>::infinity());
    const PointGrid grid(kps, max_shift_px);
    for (size_t o = 0; o < image.points2D.size(); ++o) {
      const int64_t point = o < image.point3D_ids.size() ? image.point3D_ids[o] : -1;
      if (point < 0) continue;
      ++s.observations;
      double d = 0;
      const int k = grid.Nearest(static_cast<float>(image.points2D[o].x()), static_cast<float>(image.points2D[o].y()),
                                max_shift_px, &d);
      if (k < 0 || d >= claimed[k]) continue;
      claimed[k] = d;
      carried.point3D_ids[k] = point;
    }
    for (size_t k = 0; k < kps.size(); ++k) {
      if (carried.point3D_ids[k] >= 0) tracks[carried.point3D_ids[k]].emplace_back(image_id, static_cast<int>(k));
    }
    shifts[image_id] = std::move(claimed);
    carried.num_points2D = static_cast<int64_t>(kps.size());
    out.images.emplace(image_id, std::move(carried));
  }
  s.points = static_cast<int64_t>(model.points.size());
  for (const ModelPoint& p : model.points) {
    const auto it = tracks.find(p.point3D_id);
    if (it == tracks.end()) continue;
    if (it->second.size() < 2) {
      const auto& [image_id, k] = it->second.front();
      out.images[image_id].point3D_ids[k] = -1;
      continue;
    }
    ModelPoint q = p;
    q.track = it->second;
    q.track_length = static_cast<int64_t>(q.track.size());
    out.points.push_back(std::move(q));
  }
  s.points_kept = static_cast<int64_t>(out.points.size());
  double shift_sum = 0;
  for (auto& [id, image] : out.images) {
    image.num_points3D = 0;
    for (size_t k = 0; k < image.point3D_ids.size(); ++k) {
      if (image.point3D_ids[k] < 0) continue;
      ++image.num_points3D;
      shift_sum += shifts[id][k];
    }
    s.carried += image.num_points3D;
  }
  s.mean_shift_px = s.carried > 0 ? shift_sum / static_cast<double>(s.carried) : 0;
  if (stats) *stats = s;
  return out;
}

PoseChange ComparePoses(const Model& before, const Model& after) {
  PoseChange c;
  std::vector<Eigen::Vector3d> src, dst;
  std::vector<std::pair<const ModelImage*, const ModelImage*>> shared;
  for (const auto& [id, image] : before.images) {
    const auto it = after.images.find(id);
    if (it == after.images.end() || it->second.name != image.name) continue;
    shared.emplace_back(&image, &it->second);
    src.push_back(image.Center());
    dst.push_back(it->second.Center());
  }
  c.images = static_cast<int>(shared.size());
  if (shared.size() < 3) return c;
  // The similarity from the cameras' rotations (their chordal mean: centres
  // alone leave it free about the line of a collection taken along a path),
  // then its scale and shift from the centres.
  Similarity sim;
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (const auto& [a, b] : shared) sum += b->R().transpose() * a->R();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  sim.R = svd.matrixU() * d * svd.matrixV().transpose();
  Eigen::Vector3d mean_src = Eigen::Vector3d::Zero(), mean_dst = Eigen::Vector3d::Zero();
  for (size_t k = 0; k < src.size(); ++k) {
    mean_src += src[k] / static_cast<double>(src.size());
    mean_dst += dst[k] / static_cast<double>(src.size());
  }
  double num = 0, den = 0;
  for (size_t k = 0; k < src.size(); ++k) {
    num += (dst[k] - mean_dst).dot(sim.R * (src[k] - mean_src));
    den += (src[k] - mean_src).squaredNorm();
  }
  sim.scale = den > 0 ? num / den : 1;
  sim.t = mean_dst - sim.scale * sim.R * mean_src;
  Eigen::Vector3d lo = src.front(), hi = src.front();
  for (const auto& p : src) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double size = std::max((hi - lo).norm(), 1e-12);
  std::vector<double> rotations, centres;
  for (size_t k = 0; k < shared.size(); ++k) {
    // x_after = s R x_before + t: a camera's world-to-camera rotation becomes R_before R^T.
    const Eigen::Matrix3d expected = shared[k].first->R() * sim.R.transpose();
    rotations.push_back(RotationAngleDeg(shared[k].second->R() * expected.transpose()));
    centres.push_back((sim.Apply(src[k]) - dst[k]).norm() / (sim.scale * size));
  }
  c.max_rotation_deg = *std::max_element(rotations.begin(), rotations.end());
  c.max_centre_share = *std::max_element(centres.begin(), centres.end());
  c.median_rotation_deg = Median(rotations);
  c.median_centre_share = Median(centres);
  return c;
}

}  // namespace rgm
