#include "sfm/relative_pose.h"

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

namespace rgm {
namespace {

std::vector<cv::Point2d> ToCv(const std::vector<Eigen::Vector2d>& x) {
  std::vector<cv::Point2d> out;
  out.reserve(x.size());
  for (const auto& p : x) out.emplace_back(p.x(), p.y());
  return out;
}

RelativePoseResult FromEssential(const Eigen::Matrix3d& E, const std::vector<cv::Point2d>& a,
                                 const std::vector<cv::Point2d>& b, cv::InputOutputArray mask = cv::noArray()) {
  RelativePoseResult r;
  if (a.size() < 5 || !E.allFinite() || E.norm() == 0) return r;
  cv::Mat e, R, t;
  cv::eigen2cv(E, e);
  r.num_in_front = cv::recoverPose(e, a, b, cv::Mat::eye(3, 3, CV_64F), R, t, mask);
  if (R.empty() || r.num_in_front == 0) return r;
  cv::cv2eigen(R, r.R);
  cv::cv2eigen(t, r.t);
  if (r.t.norm() > 0) r.t.normalize();
  r.success = true;
  return r;
}

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& M) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0) R = -R;
  return R;
}

RelativePoseResult FromHomography(const Camera& c1, const Camera& c2, const Eigen::Matrix3d& H,
                                  const std::vector<cv::Point2d>& a, const std::vector<cv::Point2d>& b) {
  RelativePoseResult r;
  if (a.size() < 4 || H.norm() == 0) return r;
  // H on the normalised planes.
  const Eigen::Matrix3d Hn = c2.CalibrationMatrix().inverse() * H * c1.CalibrationMatrix();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(Hn);
  const Eigen::Vector3d s = svd.singularValues();
  if (std::abs(s[0] - s[2]) < 1e-3 * s[1]) {
    // All singular values equal: a rotation, no translation.
    r.R = NearestRotation(Hn / s[1]);
    r.config = kPanoramic;
    r.num_in_front = static_cast<int>(a.size());
    r.success = true;
    return r;
  }
  cv::Mat h;
  cv::eigen2cv(Hn, h);
  std::vector<cv::Mat> Rs, ts, ns;
  cv::decomposeHomographyMat(h, cv::Mat::eye(3, 3, CV_64F), Rs, ts, ns);
  std::vector<cv::Point2f> fa(a.begin(), a.end()), fb(b.begin(), b.end());
  std::vector<int> good;
  cv::filterHomographyDecompByVisibleRefpoints(Rs, ns, fa, fb, good);
  if (good.empty()) return r;
  cv::cv2eigen(Rs[good[0]], r.R);
  cv::cv2eigen(ts[good[0]], r.t);
  r.config = r.t.norm() < 1e-9 ? kPanoramic : kPlanar;
  if (r.t.norm() > 0) r.t.normalize();
  r.num_in_front = static_cast<int>(a.size());
  r.success = true;
  return r;
}

}  // namespace

void NormalisedInliers(const Camera& c1, const Keypoints& k1, const Camera& c2, const Keypoints& k2,
                       const FeatureMatches& matches, std::vector<Eigen::Vector2d>* x1,
                       std::vector<Eigen::Vector2d>* x2) {
  x1->clear();
  x2->clear();
  for (const auto& m : matches) {
    if (m[0] >= k1.size() || m[1] >= k2.size()) continue;
    x1->push_back(c1.ImageToWorld({k1[m[0]][0], k1[m[0]][1]}));
    x2->push_back(c2.ImageToWorld({k2[m[1]][0], k2[m[1]][1]}));
  }
}

RelativePoseResult RelativePoseFromGeometry(const Camera& c1, const Camera& c2, const TwoViewGeometry& g,
                                            const std::vector<Eigen::Vector2d>& x1,
                                            const std::vector<Eigen::Vector2d>& x2) {
  const auto a = ToCv(x1), b = ToCv(x2);
  RelativePoseResult r;
  switch (g.config) {
    case kCalibrated:
      r = FromEssential(g.E, a, b);
      break;
    case kUncalibrated:
      r = FromEssential(c2.CalibrationMatrix().transpose() * g.F * c1.CalibrationMatrix(), a, b);
      break;
    case kPlanar:
    case kPanoramic:
    case kPlanarOrPanoramic:
      r = FromHomography(c1, c2, g.H, a, b);
      return r;
    default:
      return r;
  }
  r.config = g.config;
  return r;
}

RelativePoseResult EstimateRelativePose(const std::vector<Eigen::Vector2d>& x1, const std::vector<Eigen::Vector2d>& x2,
                                        double threshold, double confidence, int max_iterations, bool accurate) {
  RelativePoseResult r;
  if (x1.size() < 5 || x1.size() != x2.size()) return r;
  const auto a = ToCv(x1), b = ToCv(x2);
  cv::setRNGSeed(0);
  cv::Mat mask;
  cv::Mat e = cv::findEssentialMat(a, b, cv::Mat::eye(3, 3, CV_64F), accurate ? cv::USAC_ACCURATE : cv::RANSAC, confidence, threshold,
                                   max_iterations, mask);
  // Up to three solutions stacked: keep the one with most inliers in front.
  for (int k = 0; k + 3 <= e.rows; k += 3) {
    Eigen::Matrix3d E;
    cv::cv2eigen(cv::Mat(e.rowRange(k, k + 3)), E);
    cv::Mat m = mask.clone();
    RelativePoseResult c = FromEssential(E, a, b, m);
    if (c.success && c.num_in_front > r.num_in_front) r = c;
  }
  r.config = kCalibrated;
  return r;
}

}  // namespace rgm
