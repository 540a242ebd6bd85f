// The refinement's capture range: the seed error up to which full-resolution
// refinement (matcher/refinement.h, shipped options) brings a correspondence
// back to the truth. Pairs: a photograph and its warp by random mild
// homographies (exact ground truth); seeds: the truth moved by E px in a
// random direction, at Shi-Tomasi corners (as anchored keypoints).
//   rgm_bench_refinement IMAGE [IMAGE ...]
// Prints, per seed error, the share of seeds refined to within 1 px of the
// truth, the share accepted but wrong (> 1 px), and the share rejected.
// RGM_BENCH_SCALAR=1: the window sums without AVX2 (matcher/refinement.h);
// RGM_BENCH_COARSE_GIVE_UP=x: RefinementOptions::coarse_give_up_ncc (0: no
// give-up at the coarser levels); RGM_BENCH_WINDOW, RGM_BENCH_LEVELS, RGM_BENCH_MIN_NCC: those
// RefinementOptions.
// The precision column: the median error of the matches refined to < 1 px.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <cstdlib>
#include <random>
#include <string>

#include "matcher/refinement.h"
#include "util/allocator.h"
#include "util/image_io.h"
#include "util/threads.h"

int main(int argc, char** argv) {
  rgm::KeepLargeFreedBlocks();
  const int threads = rgm::SetThreads(0);
  const char* scalar = std::getenv("RGM_BENCH_SCALAR");
  if (scalar && std::string(scalar) == "1") rgm::SetVectorRefinement(false);
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s IMAGE [IMAGE ...]\n", argv[0]);
    return 1;
  }
  rgm::RefinementOptions o;
  if (const char* g = std::getenv("RGM_BENCH_COARSE_GIVE_UP")) o.coarse_give_up_ncc = std::atof(g);
  if (const char* g = std::getenv("RGM_BENCH_WINDOW")) o.window = std::atoi(g);
  if (const char* g = std::getenv("RGM_BENCH_LEVELS")) o.levels = std::atoi(g);
  if (const char* g = std::getenv("RGM_BENCH_MIN_NCC")) o.min_ncc = std::atof(g);
  o.Check();
  const std::vector<double> errors = {0.5, 1, 2, 3, 4, 6, 8, 10, 12, 16, 24};
  std::vector<int64_t> good(errors.size()), wrong(errors.size()), total(errors.size());
  std::vector<std::vector<float>> residual(errors.size());  // errors of the matches refined to < 1 px
  std::mt19937 rng(3);
  double seconds = 0;  // inside RefinePoints
  for (int arg = 1; arg < argc; ++arg) {
    const cv::Mat rgb = rgm::ReadImage(argv[arg]);
    const int w = rgb.cols, h = rgb.rows;
    for (int trial = 0; trial < 2; ++trial) {
      // A mild homography: a few percent of scale, rotation and perspective.
      std::uniform_real_distribution<double> u(-1, 1);
      const double s = 1 + 0.08 * u(rng), a = 0.08 * u(rng);
      cv::Matx33d H(s * std::cos(a), -s * std::sin(a), 0.02 * w * u(rng), s * std::sin(a), s * std::cos(a),
                    0.02 * h * u(rng), 2e-5 * u(rng) / (w / 1000.0), 2e-5 * u(rng) / (h / 1000.0), 1);
      const cv::Matx33d C(1, 0, w / 2.0, 0, 1, h / 2.0, 0, 0, 1);
      H = C * H * C.inv();
      cv::Mat warped;
      cv::warpPerspective(rgb, warped, cv::Mat(H), rgb.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
      warped.convertTo(warped, -1, 0.9, 12);  // some photometric change
      const rgm::RefinementImage A(rgb, o.levels), B(warped, o.levels);
      cv::Mat grey;
      cv::cvtColor(rgb, grey, cv::COLOR_RGB2GRAY);
      std::vector<cv::Point2f> corners;
      cv::goodFeaturesToTrack(grey, corners, 3000, 0.005, 8);
      std::vector<cv::Point2f> p, truth;
      std::vector<cv::Matx22f> jacobians;
      for (const auto& c : corners) {
        const cv::Vec3d q = H * cv::Vec3d(c.x, c.y, 1);
        const cv::Point2f t(q[0] / q[2], q[1] / q[2]);
        if (t.x < 30 || t.y < 30 || t.x > w - 30 || t.y > h - 30) continue;
        // The homography's local affine map at c.
        const double d = q[2];
        cv::Matx22f J;
        for (int r = 0; r < 2; ++r) {
          for (int k = 0; k < 2; ++k) J(r, k) = static_cast<float>((H(r, k) - (r == 0 ? t.x : t.y) * H(2, k)) / d);
        }
        p.push_back(c);
        truth.push_back(t);
        jacobians.push_back(J);
      }
      for (size_t e = 0; e < errors.size(); ++e) {
        std::vector<cv::Point2f> seeds;
        std::uniform_real_distribution<double> angle(0, 2 * M_PI);
        for (const auto& t : truth) {
          const double th = angle(rng);
          seeds.emplace_back(t.x + errors[e] * std::cos(th), t.y + errors[e] * std::sin(th));
        }
        const auto start = std::chrono::steady_clock::now();
        const auto refined = rgm::RefinePoints(A, B, p, seeds, jacobians, o);
        seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        for (size_t i = 0; i < refined.size(); ++i) {
          ++total[e];
          if (!refined[i].ok) continue;
          const double err = std::hypot(refined[i].x - truth[i].x, refined[i].y - truth[i].y);
          (err < 1.0 ? good : wrong)[e]++;
          if (err < 1.0) residual[e].push_back(static_cast<float>(err));
        }
      }
    }
    std::fprintf(stderr, "%s done\n", argv[arg]);
  }
  std::printf("refinement: window %d, levels %d, max shift %.0f px, min NCC %.2f\n", o.window, o.levels, o.max_shift,
              o.min_ncc);
  std::printf(
      "| seed error (px) | refined to < 1 px | their median error (px) | accepted, wrong | rejected | seeds |\n"
      "|---|---|---|---|---|---|\n");
  for (size_t e = 0; e < errors.size(); ++e) {
    const double n = std::max<int64_t>(1, total[e]);
    std::vector<float>& r = residual[e];
    double median = 0;
    if (!r.empty()) {
      std::nth_element(r.begin(), r.begin() + r.size() / 2, r.end());
      median = r[r.size() / 2];
    }
    std::printf("| %.1f | %.1f %% | %.3f | %.2f %% | %.1f %% | %lld |\n", errors[e], 100 * good[e] / n, median,
                100 * wrong[e] / n,
                100 * (total[e] - good[e] - wrong[e]) / n, static_cast<long long>(total[e]));
  }
  int64_t seeds = 0;
  for (int64_t t : total) seeds += t;
  std::printf("time: %.2f s in RefinePoints for %lld seeds, %.1f us a seed (%d threads, %s)\n", seconds,
              static_cast<long long>(seeds), 1e6 * seconds / std::max<int64_t>(1, seeds), threads,
              rgm::VectorRefinementAvailable() && !(scalar && std::string(scalar) == "1") ? "AVX2" : "scalar");
  return 0;
}
