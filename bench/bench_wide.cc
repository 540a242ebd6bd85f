// Wide-baseline robustness of a model: success rate per bin of scale change x
// in-plane rotation on synthetic planar pairs (a photograph and its warp by an
// exact homography: scale, rotation, some perspective). The homography is
// estimated by RANSAC from the matcher's certain matches; a pair succeeds
// when the mean error of the image's four corners is under 10 px (and under
// 3 px, the second figure), at the pair's resolution.
//   rgm_bench_wide MODEL|sift PAIRS_PER_BIN IMAGE [IMAGE ...]
// ("sift": OpenCV's SIFT with Lowe's ratio test, the reference.)
// RGM_BENCH_ROTATIONS=1: test-time rotations, the second image matched as
// it is and turned by 90, 180 and 270 degrees, the turn with the most
// certain pixels kept (4x the matching time) -- an experiment.
// RGM_BENCH_SCALES=1: test-time scales, also one image or the other halved
// (3x the time), the hypothesis with the most certain pixels kept.
#include <cstdio>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <memory>
#include <random>

#include "matcher/dense_matcher.h"
#include "util/image_io.h"
#include "util/threads.h"

namespace {

constexpr int kW = 640, kH = 480;

// Source crop -> target: scale s and rotation r about the centre, mild perspective.
cv::Matx33d MakeHomography(double s, double r_deg, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1, 1);
  const double r = r_deg * M_PI / 180;
  const cv::Matx33d C(1, 0, kW / 2.0, 0, 1, kH / 2.0, 0, 0, 1);
  const cv::Matx33d S(s * std::cos(r), -s * std::sin(r), 0, s * std::sin(r), s * std::cos(r), 0, 0, 0, 1);
  const cv::Matx33d P(1, 0, 0, 0, 1, 0, 1.5e-4 * u(rng), 1.5e-4 * u(rng), 1);
  return C * S * P * C.inv();
}

double CornerError(const cv::Matx33d& truth, const cv::Mat& estimate) {
  if (estimate.empty()) return 1e9;
  const cv::Matx33d E(estimate);
  double sum = 0;
  for (const cv::Point2d c : {cv::Point2d(0, 0), cv::Point2d(kW, 0), cv::Point2d(kW, kH), cv::Point2d(0, kH)}) {
    const cv::Vec3d a = truth * cv::Vec3d(c.x, c.y, 1), b = E * cv::Vec3d(c.x, c.y, 1);
    sum += std::hypot(a[0] / a[2] - b[0] / b[2], a[1] / a[2] - b[1] / b[2]);
  }
  return sum / 4;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s MODEL PAIRS_PER_BIN IMAGE [IMAGE ...]\n", argv[0]);
    return 1;
  }
  rgm::SetThreads(0);
  const bool sift = std::string(argv[1]) == "sift";
  rgm::DenseMatcherOptions mo;
  mo.weights_path = sift ? "" : argv[1];
  mo.feature_cache_mb = 0;  // every pair has new images under the same names
  std::unique_ptr<rgm::RGMDenseMatcher> matcher_ptr;
  if (!sift) matcher_ptr = std::make_unique<rgm::RGMDenseMatcher>(mo);
  const auto detector = cv::SIFT::create(4000);
  const int per_bin = std::atoi(argv[2]);
  std::vector<cv::Mat> photos;
  for (int i = 3; i < argc; ++i) {
    cv::Mat p = rgm::ReadImage(argv[i]);
    cv::resize(p, p, cv::Size(kW, kH), 0, 0, cv::INTER_AREA);
    photos.push_back(p);
  }
  const std::vector<std::pair<double, double>> scales = {{1.0, 1.4}, {1.4, 2.0}, {2.0, 3.0}, {3.0, 4.5}};
  const std::vector<std::pair<double, double>> rotations = {{0, 30}, {30, 60}, {60, 120}, {120, 180}};
  std::printf("model %s: %s\n", argv[1], sift ? "OpenCV SIFT, ratio 0.8" : matcher_ptr->Describe().c_str());
  std::printf("| scale \\\\ rotation | 0-30 deg | 30-60 deg | 60-120 deg | 120-180 deg |\n|---|---|---|---|---|\n");
  std::mt19937 rng(7);
  int all_ok = 0, all_fine = 0, all = 0;
  int pair_index = 0;
  for (const auto& [s0, s1] : scales) {
    std::printf("| %.1f-%.1fx |", s0, s1);
    for (const auto& [r0, r1] : rotations) {
      int ok = 0, fine = 0;
      for (int k = 0; k < per_bin; ++k) {
        std::uniform_real_distribution<double> us(std::log(s0), std::log(s1)), ur(r0, r1), sign(-1, 1);
        const double s = std::exp(us(rng)), r = ur(rng) * (sign(rng) < 0 ? -1 : 1);
        const cv::Mat& src = photos[pair_index++ % photos.size()];
        // Zooming in half the time, out the other half: either image may be the near one.
        const bool zoom_in = k % 2 == 0;
        const cv::Matx33d H = MakeHomography(zoom_in ? s : 1 / s, r, rng);
        cv::Mat tgt;
        cv::warpPerspective(src, tgt, cv::Mat(H), src.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
        std::vector<cv::Point2f> p, q;
        rgm::DenseMatch m;
        if (sift) {
          std::vector<cv::KeyPoint> ka, kb;
          cv::Mat da, db, ga, gb;
          cv::cvtColor(src, ga, cv::COLOR_RGB2GRAY);
          cv::cvtColor(tgt, gb, cv::COLOR_RGB2GRAY);
          detector->detectAndCompute(ga, cv::noArray(), ka, da);
          detector->detectAndCompute(gb, cv::noArray(), kb, db);
          std::vector<std::vector<cv::DMatch>> knn;
          if (!da.empty() && !db.empty()) cv::BFMatcher(cv::NORM_L2).knnMatch(da, db, knn, 2);
          for (const auto& k2 : knn) {
            if (k2.size() == 2 && k2[0].distance < 0.8f * k2[1].distance) {
              p.push_back(ka[k2[0].queryIdx].pt);
              q.push_back(kb[k2[0].trainIdx].pt);
            }
          }
        } else {
          const int turns = std::getenv("RGM_BENCH_ROTATIONS") ? 4 : 1;
          const int scalings = std::getenv("RGM_BENCH_SCALES") ? 3 : 1;
          double best = -1;
          for (int hypothesis = 0; hypothesis < turns * scalings; ++hypothesis) {
            const int turn = hypothesis % turns, scaling = hypothesis / turns;
            cv::Mat turned = tgt;
            if (turn > 0) cv::rotate(tgt, turned, turn == 1 ? cv::ROTATE_90_CLOCKWISE : turn == 2 ? cv::ROTATE_180
                                                                                       : cv::ROTATE_90_COUNTERCLOCKWISE);
            // scaling 1: the first image halved; 2: the second.
            const double sa = scaling == 1 ? 0.5 : 1.0, sb = scaling == 2 ? 0.5 : 1.0;
            cv::Mat a_in = src, b_in = turned;
            // Halved, on a canvas of the original size (the matcher brings every image to its working
            // size, so a smaller image alone would be scaled back up).
            const auto halve = [](const cv::Mat& im) {
              cv::Mat small, canvas(im.size(), im.type(), cv::Scalar::all(0));
              cv::resize(im, small, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
              small.copyTo(canvas(cv::Rect(0, 0, small.cols, small.rows)));
              return canvas;
            };
            if (sa != 1.0) a_in = halve(src);
            if (sb != 1.0) b_in = halve(turned);
            rgm::DenseMatch candidate = matcher_ptr->Match({"a", a_in}, {"b", b_in});
            candidate.MakeFullResolution();
            const double certain = cv::countNonZero(candidate.certainty_ab >= matcher_ptr->CertaintyThreshold()) /
                                   static_cast<double>(candidate.certainty_ab.total());
            if (std::getenv("RGM_BENCH_VERBOSE")) {
              std::vector<cv::Point2f> hp, hq;
              for (int y = 2; y < candidate.flow_ab.rows; y += 4) {
                for (int x = 2; x < candidate.flow_ab.cols; x += 4) {
                  if (candidate.certainty_ab.at<float>(y, x) < matcher_ptr->CertaintyThreshold()) continue;
                  const cv::Vec2f f = candidate.flow_ab.at<cv::Vec2f>(y, x);
                  hp.emplace_back(x / sa, y / sa);
                  hq.emplace_back((x + f[0]) / sb, (y + f[1]) / sb);
                }
              }
              cv::Mat he;
              if (hp.size() >= 8 && turn == 0) he = cv::findHomography(hp, hq, cv::RANSAC, 3.0);
              std::fprintf(stderr, "  hypothesis turn %d scaling %d: certain %.3f, corner error %.1f\n", turn, scaling,
                           certain, turn == 0 ? CornerError(H, he) : -1.0);
            }
            if (certain <= best) continue;
            best = certain;
            m = candidate;
            p.clear();
            q.clear();
            // Back from the turned image's pixels to the target's (W x H).
            const auto unturn = [&](float x, float y) {
              if (turn == 1) return cv::Point2f(y, kH - 1 - x);
              if (turn == 2) return cv::Point2f(kW - 1 - x, kH - 1 - y);
              if (turn == 3) return cv::Point2f(kW - 1 - y, x);
              return cv::Point2f(x, y);
            };
            for (int y = 2; y < m.flow_ab.rows; y += 4) {
              for (int x = 2; x < m.flow_ab.cols; x += 4) {
                if (m.certainty_ab.at<float>(y, x) < matcher_ptr->CertaintyThreshold()) continue;
                const cv::Vec2f f = m.flow_ab.at<cv::Vec2f>(y, x);
                p.emplace_back(x / sa, y / sa);
                q.push_back(unturn((x + f[0]) / sb, (y + f[1]) / sb));
              }
            }
          }
        }
        if (!sift && std::getenv("RGM_BENCH_VERBOSE")) {
          double mean_c = cv::mean(m.certainty_ab)[0];
          const cv::Vec2f f0 = m.flow_ab.at<cv::Vec2f>(kH / 2, kW / 2);
          const cv::Vec3d t = H * cv::Vec3d(kW / 2, kH / 2, 1);
          std::fprintf(stderr, "mean certainty %.3f; centre flow %.1f,%.1f, true %.1f,%.1f; A %dx%d B %dx%d\n", mean_c,
                       f0[0], f0[1], t[0] / t[2] - kW / 2, t[1] / t[2] - kH / 2, m.flow_ab.cols, m.flow_ab.rows,
                       m.flow_ba.cols, m.flow_ba.rows);
        }
        cv::Mat E;
        if (p.size() >= 8) E = cv::findHomography(p, q, cv::RANSAC, 3.0);
        const double err = CornerError(H, E);
        if (std::getenv("RGM_BENCH_VERBOSE")) {
          std::fprintf(stderr, "scale %.2f rotation %.0f: %zu certain matches, corner error %.1f px\n",
                       zoom_in ? s : 1 / s, r, p.size(), err);
        }
        ok += err < 10;
        fine += err < 3;
      }
      all_ok += ok, all_fine += fine, all += per_bin;
      std::printf(" %d/%d (%d) |", ok, per_bin, fine);
      std::fflush(stdout);
    }
    std::printf("\n");
  }
  std::printf("\nunder 10 px: %d of %d pairs (under 3 px: %d)\n", all_ok, all, all_fine);
  return 0;
}
