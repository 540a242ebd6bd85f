#include "sfm/two_view_geometry.h"

#include "sfm/relative_pose.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <random>

#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

struct Model {
  bool success = false;
  cv::Mat matrix;
  std::vector<uchar> mask;
  int inliers = 0;
};

int CountMask(const std::vector<uchar>& mask) {
  int n = 0;
  for (uchar m : mask) n += m ? 1 : 0;
  return n;
}

// RANSAC trials for a sample size when at least `ratio` are inliers.
int TrialsFor(const TwoViewGeometryOptions& o, int sample_size) {
  const double p = std::pow(o.min_inlier_ratio, sample_size);
  const double n = std::log(1 - o.confidence) / std::log(std::max(1e-12, 1 - p));
  return static_cast<int>(std::min<double>(o.max_num_trials, std::ceil(n)));
}

Model Finish(cv::Mat m, std::vector<uchar> mask) {
  Model model;
  if (m.empty() || m.rows < 3) return model;
  model.matrix = m.rowRange(0, 3).clone();
  model.mask = std::move(mask);
  model.inliers = CountMask(model.mask);
  model.success = model.inliers > 0;
  return model;
}

Eigen::Matrix3d ToEigen(const cv::Mat& m) {
  Eigen::Matrix3d e = Eigen::Matrix3d::Zero();
  if (!m.empty()) cv::cv2eigen(m, e);
  return e;
}

// COLMAP's watermark test: most inliers near the border of both images and
// following a pure translation.
bool DetectWatermark(const Camera& c1, const std::vector<cv::Point2f>& p1, const Camera& c2,
                     const std::vector<cv::Point2f>& p2, const std::vector<uchar>& mask,
                     const TwoViewGeometryOptions& o) {
  auto border = [&](const Camera& c, const cv::Point2f& p) {
    const double d = std::hypot(static_cast<double>(c.width), static_cast<double>(c.height));
    const double m = o.watermark_border_size * d;
    return !(p.x >= m && p.x <= c.width - m && p.y >= m && p.y <= c.height - m);
  };
  std::vector<cv::Point2f> a, b;
  int in_border = 0;
  for (size_t i = 0; i < mask.size(); ++i) {
    if (!mask[i]) continue;
    a.push_back(p1[i]);
    b.push_back(p2[i]);
    if (border(c1, p1[i]) && border(c2, p2[i])) ++in_border;
  }
  if (a.empty() || static_cast<double>(in_border) / a.size() < o.watermark_min_inlier_ratio) return false;
  // Translation RANSAC: one correspondence per hypothesis.
  std::mt19937 rng(0);
  const double thresh2 = o.max_error * o.max_error;
  int best = 0;
  const int trials = std::min<int>(static_cast<int>(a.size()), 200);
  for (int t = 0; t < trials; ++t) {
    const size_t k = rng() % a.size();
    const cv::Point2f d = b[k] - a[k];
    int support = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      const cv::Point2f r = b[i] - a[i] - d;
      support += r.dot(r) <= thresh2 ? 1 : 0;
    }
    best = std::max(best, support);
  }
  return static_cast<double>(best) / a.size() >= o.watermark_min_inlier_ratio;
}

}  // namespace

void TwoViewGeometryOptions::Check() const {
  CheckOption(max_error > 0, "SiftMatching.max_error", max_error, "must be positive (pixels)");
  CheckOption(confidence > 0 && confidence < 1, "SiftMatching.confidence", confidence, "must be in (0, 1)");
  CheckOption(max_num_trials > 0, "SiftMatching.max_num_trials", max_num_trials, "must be positive");
  CheckOption(min_inlier_ratio > 0 && min_inlier_ratio <= 1, "SiftMatching.min_inlier_ratio", min_inlier_ratio,
              "must be in (0, 1]");
  CheckOption(min_num_inliers >= 0, "SiftMatching.min_num_inliers", min_num_inliers, "must not be negative");
  RGM_CHECK(min_E_F_inlier_ratio >= 0 && max_H_inlier_ratio >= 0)
      << "TwoViewGeometryOptions: the inlier ratios must not be negative";  // not flags
}

namespace {

// COLMAP's choice between the models (TwoViewGeometry::Estimate*): the
// configuration into `g`, and the inlier mask of the model that defines the
// inliers; nullptr (and kDegenerate) when none has enough.
const std::vector<uchar>* ChooseConfiguration(const Model& E, const Model& F, const Model& H, bool calibrated,
                                              const TwoViewGeometryOptions& o, TwoViewGeometry* g) {
  const int min = o.min_num_inliers;
  const std::vector<uchar>* best = nullptr;
  // An epipolar model defines the inliers (`mask`, `num` of them): planar or
  // panoramic when H explains as many (`h_ratio`), H's inliers then when more.
  const auto epipolar = [&](const std::vector<uchar>* mask, int num, double h_ratio, int config) {
    best = mask;
    if (h_ratio > o.max_H_inlier_ratio) {
      g->config = kPlanarOrPanoramic;
      if (H.inliers > num) best = &H.mask;
    } else {
      g->config = config;
    }
  };
  if (calibrated) {
    if ((!E.success && !F.success && !H.success) || (E.inliers < min && F.inliers < min && H.inliers < min)) {
      g->config = kDegenerate;
      return nullptr;
    }
    const double ef = F.inliers > 0 ? static_cast<double>(E.inliers) / F.inliers : 0.0;
    const double hf = F.inliers > 0 ? static_cast<double>(H.inliers) / F.inliers : 0.0;
    const double he = E.inliers > 0 ? static_cast<double>(H.inliers) / E.inliers : 0.0;
    if (E.success && ef > o.min_E_F_inlier_ratio && E.inliers >= min) {
      epipolar(E.inliers >= F.inliers ? &E.mask : &F.mask, std::max(E.inliers, F.inliers), he, kCalibrated);
    } else if (F.success && F.inliers >= min) {
      epipolar(&F.mask, F.inliers, hf, kUncalibrated);
    } else if (H.success && H.inliers >= min) {
      best = &H.mask;
      g->config = kPlanarOrPanoramic;
    } else {
      g->config = kDegenerate;
      return nullptr;
    }
  } else {
    if ((!F.success && !H.success) || (F.inliers < min && H.inliers < min)) {
      g->config = kDegenerate;
      return nullptr;
    }
    const double hf = F.inliers > 0 ? static_cast<double>(H.inliers) / F.inliers : 0.0;
    g->config = hf > o.max_H_inlier_ratio ? kPlanarOrPanoramic : kUncalibrated;
    if (!F.success) {
      g->config = kDegenerate;
      return nullptr;
    }
    best = &F.mask;
  }
  return best;
}

}  // namespace

TwoViewGeometry EstimateTwoViewGeometry(const Camera& c1, const Keypoints& k1, const Camera& c2, const Keypoints& k2,
                                        const FeatureMatches& matches, const TwoViewGeometryOptions& o,
                                        TwoViewGeometryStats* stats) {
  TwoViewGeometry g;
  if (stats) *stats = TwoViewGeometryStats{static_cast<int>(matches.size())};
  if (static_cast<int>(matches.size()) < std::max(o.min_num_inliers, 8)) {
    g.config = kDegenerate;
    return g;
  }
  std::vector<cv::Point2f> p1, p2;
  std::vector<cv::Point2d> n1, n2;
  for (const auto& m : matches) {
    const auto& a = k1.at(m[0]);
    const auto& b = k2.at(m[1]);
    p1.emplace_back(a[0], a[1]);
    p2.emplace_back(b[0], b[1]);
    const Eigen::Vector2d na = c1.ImageToWorld({a[0], a[1]}), nb = c2.ImageToWorld({b[0], b[1]});
    n1.emplace_back(na.x(), na.y());
    n2.emplace_back(nb.x(), nb.y());
  }
  const bool calibrated = c1.prior_focal_length && c2.prior_focal_length;
  Model E, F, H;
  cv::setRNGSeed(0);
  {
    std::vector<uchar> mask;
    cv::Mat f = cv::findFundamentalMat(p1, p2, cv::USAC_ACCURATE, o.max_error, o.confidence, TrialsFor(o, 7), mask);
    F = Finish(f, mask);
  }
  {
    std::vector<uchar> mask;
    cv::Mat h = cv::findHomography(p1, p2, cv::USAC_ACCURATE, o.max_error, mask, TrialsFor(o, 4), o.confidence);
    H = Finish(h, mask);
  }
  if (calibrated) {
    const double thresh = 0.5 * (c1.ImageToWorldThreshold(o.max_error) + c2.ImageToWorldThreshold(o.max_error));
    std::vector<uchar> mask;
    cv::Mat e = cv::findEssentialMat(n1, n2, cv::Mat::eye(3, 3, CV_64F), cv::USAC_ACCURATE, o.confidence, thresh,
                                     TrialsFor(o, 5), mask);
    E = Finish(e, mask);
  }
  if (stats) {
    stats->E_inliers = E.inliers;
    stats->F_inliers = F.inliers;
    stats->H_inliers = H.inliers;
  }
  g.F = ToEigen(F.matrix);
  g.H = ToEigen(H.matrix);
  g.E = ToEigen(E.matrix);
  const int min = o.min_num_inliers;
  const std::vector<uchar>* best = ChooseConfiguration(E, F, H, calibrated, o, &g);
  if (!best) return g;  // degenerate
  for (size_t i = 0; i < matches.size(); ++i) {
    if ((*best)[i]) g.inlier_matches.push_back(matches[i]);
  }
  if (static_cast<int>(g.inlier_matches.size()) < min) {
    g.config = kDegenerate;
    g.inlier_matches.clear();
    return g;
  }
  if (o.detect_watermark && DetectWatermark(c1, p1, c2, p2, *best, o)) g.config = kWatermark;
  if (o.compute_relative_pose) {
    if (g.config == kUncalibrated || (g.config == kPlanarOrPanoramic && !calibrated)) {
      // The essential matrix implied by F and the current intrinsics.
      g.E = c2.CalibrationMatrix().transpose() * g.F * c1.CalibrationMatrix();
    }
    std::vector<Eigen::Vector2d> a, b;
    for (size_t i = 0; i < matches.size(); ++i) {
      if (!(*best)[i]) continue;
      a.emplace_back(n1[i].x, n1[i].y);
      b.emplace_back(n2[i].x, n2[i].y);
    }
    const RelativePoseResult pose = RelativePoseFromGeometry(c1, c2, g, a, b);
    if (pose.success) {
      const Eigen::Quaterniond q(pose.R);
      g.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
      g.tvec = pose.t;
      if (g.config == kPlanarOrPanoramic) g.config = pose.config;
    }
  }
  return g;
}

}  // namespace rgm
