#include "synth/renderer.h"

#include <Eigen/Dense>
#include <limits>
#include <opencv2/imgproc.hpp>

namespace rgm {
namespace {

struct PreparedQuad {
  Eigen::Vector3d origin, normal;
  Eigen::Matrix<double, 2, 3> dual;  // (s, t) = dual * (P - origin)
  double texels_per_unit;            // texture resolution on the surface
  int texture;
  double repeat_u, repeat_v;
};

struct Hit {
  double lambda = std::numeric_limits<double>::infinity();
  int quad = -1;
  double s = 0, t = 0;
};

std::vector<PreparedQuad> Prepare(const Scene& scene) {
  std::vector<PreparedQuad> out;
  for (const Quad& q : scene.quads) {
    PreparedQuad p;
    p.origin = q.origin;
    p.normal = q.edge_u.cross(q.edge_v).normalized();
    Eigen::Matrix<double, 3, 2> M;
    M.col(0) = q.edge_u;
    M.col(1) = q.edge_v;
    p.dual = (M.transpose() * M).inverse() * M.transpose();
    const int size = scene.textures[q.texture].cols;
    p.texels_per_unit = std::max(size * q.repeat_u / q.edge_u.norm(), size * q.repeat_v / q.edge_v.norm());
    p.texture = q.texture;
    p.repeat_u = q.repeat_u;
    p.repeat_v = q.repeat_v;
    out.push_back(p);
  }
  return out;
}

Hit Cast(const std::vector<PreparedQuad>& quads, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) {
  Hit best;
  for (size_t i = 0; i < quads.size(); ++i) {
    const PreparedQuad& q = quads[i];
    const double denom = q.normal.dot(dir);
    if (std::abs(denom) < 1e-12) continue;
    const double lambda = q.normal.dot(q.origin - origin) / denom;
    if (lambda <= 1e-6 || lambda >= best.lambda) continue;
    const Eigen::Vector2d st = q.dual * (origin + lambda * dir - q.origin);
    if (st.x() < 0 || st.x() > 1 || st.y() < 0 || st.y() > 1) continue;
    best.lambda = lambda;
    best.quad = static_cast<int>(i);
    best.s = st.x();
    best.t = st.y();
  }
  return best;
}

// Bilinear sample with wrap-around of a mip level.
cv::Vec3f SampleWrap(const cv::Mat& tex, double u, double v) {
  const int w = tex.cols, h = tex.rows;
  u = u * w - 0.5;
  v = v * h - 0.5;
  const double fu = std::floor(u), fv = std::floor(v);
  const double au = u - fu, av = v - fv;
  auto at = [&](int x, int y) {
    x = ((x % w) + w) % w;
    y = ((y % h) + h) % h;
    const cv::Vec3b p = tex.at<cv::Vec3b>(y, x);
    return cv::Vec3f(p[0], p[1], p[2]);
  };
  const int x0 = static_cast<int>(fu), y0 = static_cast<int>(fv);
  return (1 - au) * (1 - av) * at(x0, y0) + au * (1 - av) * at(x0 + 1, y0) + (1 - au) * av * at(x0, y0 + 1) +
         au * av * at(x0 + 1, y0 + 1);
}

}  // namespace

RenderResult Render(const Scene& scene, const PinholeCamera& cam, bool supersample) {
  const auto quads = Prepare(scene);
  // Mip pyramids of every texture.
  std::vector<std::vector<cv::Mat>> mips(scene.textures.size());
  for (size_t i = 0; i < scene.textures.size(); ++i) {
    mips[i].push_back(scene.textures[i]);
    while (mips[i].back().cols > 4) {
      cv::Mat down;
      cv::pyrDown(mips[i].back(), down);
      mips[i].push_back(down);
    }
  }
  RenderResult out;
  out.image.create(cam.height, cam.width, CV_8UC3);
  out.depth.create(cam.height, cam.width, CV_32F);
  const Eigen::Matrix3d Rt = cam.R.transpose();
  const Eigen::Vector3d centre = cam.Center();
  const double focal = 0.5 * (cam.fx + cam.fy);
  const std::vector<std::pair<double, double>> offsets =
      supersample ? std::vector<std::pair<double, double>>{{-0.25, -0.25}, {0.25, -0.25}, {-0.25, 0.25}, {0.25, 0.25}}
                  : std::vector<std::pair<double, double>>{{0.0, 0.0}};
  cv::parallel_for_(cv::Range(0, cam.height), [&](const cv::Range& rows) {
    for (int y = rows.start; y < rows.end; ++y) {
      for (int x = 0; x < cam.width; ++x) {
        auto ray = [&](double px, double py) {
          return Eigen::Vector3d(Rt * Eigen::Vector3d((px - cam.cx) / cam.fx, (py - cam.cy) / cam.fy, 1.0));
        };
        const Hit centre_hit = Cast(quads, centre, ray(x, y));
        out.depth.at<float>(y, x) = centre_hit.quad >= 0 ? static_cast<float>(centre_hit.lambda) : 0.f;
        cv::Vec3f colour(0, 0, 0);
        for (const auto& [ox, oy] : offsets) {
          const Eigen::Vector3d dir = ray(x + ox, y + oy);
          const Hit hit = supersample ? Cast(quads, centre, dir) : centre_hit;
          if (hit.quad < 0) continue;
          const PreparedQuad& q = quads[hit.quad];
          // Texels per pixel: distance / focal / |cos| world units per pixel.
          const double cosine = std::max(0.05, std::abs(q.normal.dot(dir.normalized())));
          const double world_per_pixel = hit.lambda * dir.norm() / focal / std::sqrt(cosine);
          const double texels = world_per_pixel * q.texels_per_unit * (supersample ? 0.5 : 1.0);
          const auto& pyramid = mips[q.texture];
          const int level = std::clamp(static_cast<int>(std::floor(std::log2(std::max(texels, 1.0)))), 0,
                                       static_cast<int>(pyramid.size()) - 1);
          // Simple shading so that faces differ a little.
          const double shade = 0.75 + 0.25 * cosine;
          colour += shade * SampleWrap(pyramid[level], hit.s * q.repeat_u, hit.t * q.repeat_v);
        }
        colour *= 1.0 / offsets.size();
        out.image.at<cv::Vec3b>(y, x) = cv::Vec3b(cv::saturate_cast<uint8_t>(colour[0]),
                                                  cv::saturate_cast<uint8_t>(colour[1]),
                                                  cv::saturate_cast<uint8_t>(colour[2]));
      }
    }
  });
  return out;
}

cv::Mat FlowFromDepth(const cv::Mat& depth_ref, const PinholeCamera& ref, const PinholeCamera& tgt, cv::Mat* in_front) {
  cv::Mat flow(depth_ref.size(), CV_32FC2, cv::Scalar(0, 0));
  if (in_front) *in_front = cv::Mat::zeros(depth_ref.size(), CV_8U);
  for (int y = 0; y < depth_ref.rows; ++y) {
    for (int x = 0; x < depth_ref.cols; ++x) {
      const float d = depth_ref.at<float>(y, x);
      if (d <= 0) continue;
      const Eigen::Vector3d world = ref.Unproject(Eigen::Vector2d(x, y), d);
      Eigen::Vector2d q;
      double depth_t;
      if (!tgt.Project(world, &q, &depth_t)) continue;
      flow.at<cv::Vec2f>(y, x) = cv::Vec2f(static_cast<float>(q.x() - x), static_cast<float>(q.y() - y));
      if (in_front) in_front->at<uint8_t>(y, x) = 1;
    }
  }
  return flow;
}

cv::Mat ForwardBackwardValid(const cv::Mat& flow_fw, const cv::Mat& flow_bw, double alpha1, double alpha2) {
  cv::Mat valid = cv::Mat::zeros(flow_fw.size(), CV_8U);
  const int w = flow_bw.cols, h = flow_bw.rows;
  for (int y = 0; y < flow_fw.rows; ++y) {
    for (int x = 0; x < flow_fw.cols; ++x) {
      const cv::Vec2f f = flow_fw.at<cv::Vec2f>(y, x);
      const double tx = x + f[0], ty = y + f[1];
      if (tx < 0 || ty < 0 || tx > w - 1 || ty > h - 1) continue;
      // Bilinear sample of the backward flow at the target position.
      const int x0 = std::min(static_cast<int>(tx), w - 2 < 0 ? 0 : w - 2);
      const int y0 = std::min(static_cast<int>(ty), h - 2 < 0 ? 0 : h - 2);
      const double ax = tx - x0, ay = ty - y0;
      const cv::Vec2f b = (1 - ax) * (1 - ay) * flow_bw.at<cv::Vec2f>(y0, x0) +
                          ax * (1 - ay) * flow_bw.at<cv::Vec2f>(y0, std::min(x0 + 1, w - 1)) +
                          (1 - ax) * ay * flow_bw.at<cv::Vec2f>(std::min(y0 + 1, h - 1), x0) +
                          ax * ay * flow_bw.at<cv::Vec2f>(std::min(y0 + 1, h - 1), std::min(x0 + 1, w - 1));
      const double sx = f[0] + b[0], sy = f[1] + b[1];
      const double lhs = sx * sx + sy * sy;
      const double rhs = alpha1 * (f[0] * f[0] + f[1] * f[1] + b[0] * b[0] + b[1] * b[1]) + alpha2;
      if (lhs < rhs) valid.at<uint8_t>(y, x) = 1;
    }
  }
  return valid;
}

FlowSample RenderPair(const Scene& scene, const PinholeCamera& a, const PinholeCamera& b, FlowSample* reverse,
                      bool supersample) {
  const RenderResult ra = Render(scene, a, supersample), rb = Render(scene, b, supersample);
  cv::Mat front_ab, front_ba;
  const cv::Mat ab = FlowFromDepth(ra.depth, a, b, &front_ab);
  const cv::Mat ba = FlowFromDepth(rb.depth, b, a, &front_ba);
  FlowSample s;
  s.image0 = ra.image;
  s.image1 = rb.image;
  s.flow = ab;
  s.valid = ForwardBackwardValid(ab, ba) & front_ab & (ra.depth > 0) / 255;
  if (reverse) {
    reverse->image0 = rb.image;
    reverse->image1 = ra.image;
    reverse->flow = ba;
    reverse->valid = ForwardBackwardValid(ba, ab) & front_ba & (rb.depth > 0) / 255;
  }
  return s;
}

}  // namespace rgm
