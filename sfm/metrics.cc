#include "sfm/metrics.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <numeric>
#include <sstream>

#include "util/logging.h"

namespace rgm {

Similarity AlignPoints(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  RGM_CHECK(src.size() == dst.size() && src.size() >= 3) << "alignment needs >= 3 point pairs";
  Eigen::Matrix3Xd a(3, src.size()), b(3, dst.size());
  for (size_t i = 0; i < src.size(); ++i) {
    a.col(i) = src[i];
    b.col(i) = dst[i];
  }
  const Eigen::Matrix4d T = Eigen::umeyama(a, b, true);
  Similarity s;
  s.scale = T.block<3, 3>(0, 0).col(0).norm();
  s.R = T.block<3, 3>(0, 0) / s.scale;
  s.t = T.block<3, 1>(0, 3);
  return s;
}

double RotationAngleDeg(const Eigen::Matrix3d& R) {
  // atan2 of sine and cosine: accurate for small angles too (acos is not).
  const Eigen::Vector3d v(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  return std::atan2(0.5 * v.norm(), 0.5 * (R.trace() - 1.0)) * 180.0 / M_PI;
}

double AngleBetweenDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double na = a.norm(), nb = b.norm();
  if (na == 0 || nb == 0) return 0.0;
  return std::acos(std::clamp(a.dot(b) / (na * nb), -1.0, 1.0)) * 180.0 / M_PI;
}

AbsoluteErrors CompareToGroundTruth(const Model& model, const Model& gt) {
  AbsoluteErrors e;
  e.total = static_cast<int>(gt.images.size());
  std::map<std::string, const ModelImage*> by_name;
  for (const auto& [id, im] : model.images) by_name[im.name] = &im;
  std::vector<const ModelImage*> est, ref;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const auto& [id, im] : gt.images) {
    lo = lo.cwiseMin(im.Center());
    hi = hi.cwiseMax(im.Center());
    auto it = by_name.find(im.name);
    if (it == by_name.end()) continue;
    est.push_back(it->second);
    ref.push_back(&im);
  }
  e.scene_size = gt.images.empty() ? 0.0 : (hi - lo).norm();
  e.registered = static_cast<int>(est.size());
  if (est.size() < 3) return e;
  std::vector<Eigen::Vector3d> src, dst;
  for (size_t i = 0; i < est.size(); ++i) {
    src.push_back(est[i]->Center());
    dst.push_back(ref[i]->Center());
  }
  const Similarity s = AlignPoints(src, dst);
  // Rotations are compared after their own best alignment, so noise in the
  // centres does not tilt them: the medoid of the per-image offsets
  // R_est^T R_gt, refined by the chordal mean over the better half of images.
  std::vector<Eigen::Matrix3d> offsets;
  for (size_t i = 0; i < est.size(); ++i) offsets.push_back(est[i]->R().transpose() * ref[i]->R());
  auto errors_under = [&](const Eigen::Matrix3d& A) {
    std::vector<double> err;
    for (size_t i = 0; i < est.size(); ++i) err.push_back(RotationAngleDeg(est[i]->R() * A * ref[i]->R().transpose()));
    return err;
  };
  Eigen::Matrix3d A = offsets[0];
  double best = std::numeric_limits<double>::infinity();
  for (const auto& candidate : offsets) {
    const auto err = errors_under(candidate);
    const double total = std::accumulate(err.begin(), err.end(), 0.0);
    if (total < best) best = total, A = candidate;
  }
  {
    const auto err = errors_under(A);
    const double median = Median(err);
    Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
    for (size_t i = 0; i < est.size(); ++i) {
      if (err[i] <= median) sum += offsets[i];
    }
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
    D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
    A = svd.matrixU() * D * svd.matrixV().transpose();  // R_est A ~ R_gt
  }
  for (size_t i = 0; i < est.size(); ++i) {
    e.rotation_deg.push_back(RotationAngleDeg(est[i]->R() * A * ref[i]->R().transpose()));
    e.centre_error.push_back((s.Apply(src[i]) - dst[i]).norm());
    e.names.push_back(ref[i]->name);
  }
  return e;
}

void RelativePose(const ModelImage& a, const ModelImage& b, Eigen::Matrix3d* R, Eigen::Vector3d* t) {
  *R = b.R() * a.R().transpose();
  *t = b.tvec - *R * a.tvec;
}

double RelativePoseError(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                         const Eigen::Vector3d& t_gt, double* rotation_error, double* translation_error) {
  const double r = RotationAngleDeg(R_est * R_gt.transpose());
  double t = AngleBetweenDeg(t_est, t_gt);
  if (t_est.norm() == 0 || t_gt.norm() == 0) t = 90.0;  // no direction to compare
  if (rotation_error) *rotation_error = r;
  if (translation_error) *translation_error = t;
  return std::max(r, t);
}

std::vector<double> PoseAuc(std::vector<double> errors, const std::vector<double>& thresholds) {
  std::vector<double> aucs;
  if (errors.empty()) return std::vector<double>(thresholds.size(), 0.0);
  std::sort(errors.begin(), errors.end());
  const double n = static_cast<double>(errors.size());
  for (double t : thresholds) {
    // Trapezoidal area under the recall curve through (0, 0), (e_i, i/n),
    // closed flat at t, as SuperGlue's pose_auc (np.trapz).
    double area = 0, prev_e = 0, prev_r = 0;
    for (size_t i = 0; i < errors.size(); ++i) {
      const double e = errors[i];
      if (!(e < t)) break;
      const double r = (i + 1) / n;
      area += (e - prev_e) * 0.5 * (prev_r + r);
      prev_e = e;
      prev_r = r;
    }
    area += (t - prev_e) * prev_r;
    aucs.push_back(100.0 * area / t);
  }
  return aucs;
}

std::vector<double> Errors(const std::vector<PairPoseError>& pairs) {
  std::vector<double> e;
  for (const auto& p : pairs) e.push_back(p.Error());
  return e;
}

std::vector<PairPoseError> PairwisePoseErrors(const Model& model, const Model& gt) {
  std::map<std::string, const ModelImage*> by_name;
  for (const auto& [id, im] : model.images) by_name[im.name] = &im;
  std::vector<const ModelImage*> g;
  for (const auto& [id, im] : gt.images) g.push_back(&im);
  std::vector<PairPoseError> errors;
  for (size_t i = 0; i < g.size(); ++i) {
    for (size_t j = i + 1; j < g.size(); ++j) {
      PairPoseError pe;
      pe.name1 = g[i]->name;
      pe.name2 = g[j]->name;
      auto a = by_name.find(g[i]->name), b = by_name.find(g[j]->name);
      if (a != by_name.end() && b != by_name.end()) {
        Eigen::Matrix3d Rg, Re;
        Eigen::Vector3d tg, te;
        RelativePose(*g[i], *g[j], &Rg, &tg);
        RelativePose(*a->second, *b->second, &Re, &te);
        RelativePoseError(Re, te, Rg, tg, &pe.rotation_deg, &pe.translation_deg);
      }
      errors.push_back(pe);
    }
  }
  return errors;
}

void WritePairErrors(const std::vector<PairPoseError>& pairs, const std::string& path) {
  std::ofstream out(path);
  if (!out) RGM_USER_ERROR << path << ": cannot write";
  out << "name1,name2,matches,rotation_deg,translation_deg,error\n" << std::setprecision(8);
  for (const auto& p : pairs) {
    out << p.name1 << "," << p.name2 << "," << p.num_matches << "," << p.rotation_deg << "," << p.translation_deg << ","
        << p.Error() << "\n";
  }
}

std::vector<PairPoseError> ReadPairErrors(const std::string& path) {
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": cannot open the pair errors";
  std::vector<PairPoseError> pairs;
  std::string line;
  std::getline(in, line);
  int number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty()) continue;
    std::stringstream s(line);
    std::vector<std::string> cells;
    std::string cell;
    while (std::getline(s, cell, ',')) cells.push_back(cell);
    if (cells.size() != 6) RGM_USER_ERROR << path << ":" << number << ": expected 6 comma-separated columns";
    PairPoseError p;
    p.name1 = cells[0];
    p.name2 = cells[1];
    try {
      p.num_matches = std::stoi(cells[2]);
      p.rotation_deg = std::stod(cells[3]);
      p.translation_deg = std::stod(cells[4]);
    } catch (const std::exception&) {
      RGM_USER_ERROR << path << ":" << number << ": not a number";
    }
    pairs.push_back(p);
  }
  return pairs;
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace rgm
