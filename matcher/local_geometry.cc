#include "matcher/local_geometry.h"

#include "util/logging.h"

namespace rgm {

cv::Matx22f FlowJacobian(const cv::Mat& flow, float x, float y, float step) {
  return FlowJacobianAt([&](int ix, int iy) { return flow.at<cv::Vec2f>(iy, ix); }, flow.cols, flow.rows, x, y, step);
}

LocalAffineField::LocalAffineField(std::vector<std::pair<cv::Point2f, cv::Point2f>> pairs, double radius)
    : pairs_(std::move(pairs)), radius_(radius) {
  RGM_CHECK(radius > 0) << "radius must be positive";
  for (size_t n = 0; n < pairs_.size(); ++n) {
    grid_[Key(static_cast<int64_t>(std::floor(pairs_[n].first.x / radius_)),
              static_cast<int64_t>(std::floor(pairs_[n].first.y / radius_)))]
        .push_back(static_cast<int>(n));
  }
}

bool LocalAffineField::At(float x, float y, int min_neighbours, cv::Matx22f* jacobian) const {
  // Normal equations of [x y 1] -> x' and -> y', centred at (x, y).
  cv::Matx33d ata = cv::Matx33d::zeros();
  cv::Vec3d atx(0, 0, 0), aty(0, 0, 0);
  int count = 0;
  const int64_t cx = static_cast<int64_t>(std::floor(x / radius_)), cy = static_cast<int64_t>(std::floor(y / radius_));
  for (int64_t dy = -1; dy <= 1; ++dy) {
    for (int64_t dx = -1; dx <= 1; ++dx) {
      const auto it = grid_.find(Key(cx + dx, cy + dy));
      if (it == grid_.end()) continue;
      for (int m : it->second) {
        const cv::Point2f& a = pairs_[m].first;
        const double u = a.x - x, v = a.y - y;
        if (u * u + v * v > radius_ * radius_) continue;
        const cv::Vec3d row(u, v, 1);
        ata += row * row.t();
        atx += row * static_cast<double>(pairs_[m].second.x);
        aty += row * static_cast<double>(pairs_[m].second.y);
        ++count;
      }
    }
  }
  if (count < min_neighbours) return false;
  cv::Vec3d sx, sy;
  if (!cv::solve(ata, atx, sx, cv::DECOMP_SVD) || !cv::solve(ata, aty, sy, cv::DECOMP_SVD)) return false;
  *jacobian = cv::Matx22f(static_cast<float>(sx[0]), static_cast<float>(sx[1]), static_cast<float>(sy[0]),
                          static_cast<float>(sy[1]));
  const float det = (*jacobian)(0, 0) * (*jacobian)(1, 1) - (*jacobian)(0, 1) * (*jacobian)(1, 0);
  return std::isfinite(det) && det > 0.05f && det < 20.0f;
}

}  // namespace rgm
