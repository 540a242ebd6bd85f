// Wide-baseline robustness of a model: success rate per bin of scale change x
// in-plane rotation on synthetic planar pairs (a photograph and its warp by an
// exact homography: scale, rotation, some perspective). The homography is
// estimated by RANSAC from the matcher's refined matches; a pair succeeds
// when the mean error of the image's four corners is under 10 px (and under
// 3 px, the second figure), at the pair's resolution.
//   rgm_bench_wide MODEL|sift PAIRS_PER_BIN IMAGE [IMAGE ...]
// ("sift": OpenCV's SIFT with Lowe's ratio test, the reference.)
// The network's pairs go through what rgm match does to each pair: anchors
// looked up and refined at full resolution; where the first pass is weak, the
// pair aligned and matched again (matcher/alignment.h); the homography is
// then fitted to the refined matches. RGM_BENCH_ALIGN=0: the first pass alone;
// RGM_BENCH_FEATURES=none|sift|orb|akaze: the feature hypothesis; RGM_BENCH_ADJUST=0:
// the matches as snapped, without keypoint adjustment; RGM_BENCH_SNAP / RGM_BENCH_MAX_MOVE: the
// snap radius and the adjustment's largest move (px); RGM_BENCH_MAX_MATCH_ERROR: the re-check
// after adjustment (px, 0: off); RGM_BENCH_MIN_OVERLAP: --Matcher.min_overlap; RGM_BENCH_MAX_IMAGE_SIZE:
// --Matcher.max_image_size; RGM_BENCH_ITERATIONS: --Matcher.iterations; RGM_BENCH_SEARCH=0: no
// coarse search over turns and scales.
#include <cstdio>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <memory>
#include <algorithm>
#include <random>

#include "matcher/alignment.h"
#include "matcher/anchors.h"
#include "matcher/dense_matcher.h"
#include "matcher/keypoint_adjustment.h"
#include "sfm/keypoint_merging.h"
#include "util/allocator.h"
#include "util/options.h"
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
  rgm::KeepLargeFreedBlocks();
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
  rgm::AnchorOptions anchor_options;  // rgm match's defaults
  const rgm::RefinementOptions refinement;
  mo.full_resolution = false;  // anchors look the flow up at points
  mo.refined_at_full_resolution = true;  // and refine it there, as rgm match does
  if (const char* e = std::getenv("RGM_BENCH_MIN_OVERLAP")) mo.min_overlap = std::atof(e);
  if (const char* e = std::getenv("RGM_BENCH_MAX_IMAGE_SIZE")) mo.max_image_size = std::atoi(e);
  if (const char* e = std::getenv("RGM_BENCH_ITERATIONS")) mo.iterations = e;
  if (!sift) {
    matcher_ptr = std::make_unique<rgm::RGMDenseMatcher>(mo);
    anchor_options.min_certainty = matcher_ptr->CertaintyThreshold();
  }
  const auto detector = cv::SIFT::create(4000);
  rgm::AlignmentOptions align;
  if (const char* e = std::getenv("RGM_BENCH_ALIGN")) align.enabled = std::string(e) != "0";
  if (const char* e = std::getenv("RGM_BENCH_FEATURES")) {
    align.features = rgm::ParseChoice(rgm::AlignmentFeaturesChoices(), e, "RGM_BENCH_FEATURES");
  }
  if (const char* e = std::getenv("RGM_BENCH_SEARCH")) align.search = std::string(e) != "0";
  rgm::PairAligner aligner(align);
  // As rgm match sets it (pipeline/match_stage.cc).
  if (matcher_ptr) aligner.SetBfloat16(rgm::PrecisionNameIsBfloat16(matcher_ptr->PrecisionName()));
  const bool adjust = !std::getenv("RGM_BENCH_ADJUST") || std::string(std::getenv("RGM_BENCH_ADJUST")) != "0";
  rgm::KeypointAdjustmentOptions adjustment;  // rgm match's defaults
  if (const char* e = std::getenv("RGM_BENCH_SNAP")) anchor_options.snap_radius = std::atof(e);
  if (const char* e = std::getenv("RGM_BENCH_MAX_MOVE")) adjustment.max_move = std::atof(e);
  if (const char* e = std::getenv("RGM_BENCH_MAX_MATCH_ERROR")) adjustment.max_match_error = std::atof(e);
  const int per_bin = std::atoi(argv[2]);
  std::vector<cv::Mat> photos;
  for (int i = 3; i < argc; ++i) {
    cv::Mat p = rgm::ReadImage(argv[i]);
    cv::resize(p, p, cv::Size(kW, kH), 0, 0, cv::INTER_AREA);
    photos.push_back(p);
  }
  const std::vector<std::pair<double, double>> scales = {{1.0, 1.4}, {1.4, 2.0}, {2.0, 3.0}, {3.0, 4.5}};
  const std::vector<std::pair<double, double>> rotations = {{0, 30}, {30, 60}, {60, 120}, {120, 180}};
  std::printf("model %s: %s%s\n", argv[1], sift ? "OpenCV SIFT, ratio 0.8" : matcher_ptr->Describe().c_str(),
              sift ? "" : (", " + aligner.Fingerprint()).c_str());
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
          // What rgm match does to a pair: anchors fixed per image, the first pass looked up and refined
          // there; where its support is weak, the pair aligned by the best hypothesis and matched again
          // (matcher/alignment.h; rgm match does it after the guided rounds, which need third images). Named per pair: the aligner keeps each image's features by name.
          const rgm::ImageView va{"a" + std::to_string(pair_index), src}, vb{"b" + std::to_string(pair_index), tgt};
          const rgm::RefinementImage ga(src, refinement.levels), gb(tgt, refinement.levels);
          const rgm::AnchorPoints aa = rgm::DetectAnchors(ga, anchor_options), ab = rgm::DetectAnchors(gb, anchor_options);
          m = matcher_ptr->Match(va, vb);
          auto first = rgm::MatchAnchors(m, aa, ab, ga, gb, anchor_options, refinement, nullptr);
          rgm::AlignedPairResult r;
          if (align.enabled) {
            r = rgm::AlignWeakPair(*matcher_ptr, aligner, va, vb, std::move(first), aa, ab, ga, gb, anchor_options,
                                   refinement);
          } else {
            r.matches = std::move(first);
          }
          // Then, as rgm match does after merging, each track's keypoints adjusted onto one physical point
          // (here tracks of two: the pair's matches between its anchors).
          if (adjust) {
            // Matches to keypoint indices as rgm match merges them (the anchors are the fixed keypoints).
            const std::vector<rgm::AnchorPoints> anchors = {aa, ab};
            rgm::MergedMatches merged =
                rgm::MergeCorrespondences(2, {{0, 1, r.matches}}, rgm::KeypointMergeOptions(), &anchors);
            std::vector<rgm::KeypointPairMatches> pairs = {{0, 1, merged.pairs[0].matches}};
            std::vector<rgm::AnchorPoints>& keypoints = merged.keypoints;
            const std::vector<std::shared_ptr<const rgm::RefinementImage>> images = {
                std::make_shared<const rgm::RefinementImage>(ga), std::make_shared<const rgm::RefinementImage>(gb)};
            rgm::AdjustKeypoints(pairs, [&](int i) { return images[i]; }, refinement, adjustment, &keypoints);
            rgm::DropInconsistentMatches(&pairs, [&](int i) { return images[i]; }, refinement, adjustment, keypoints);
            for (const auto& mm : pairs[0].matches) {
              const auto& a = keypoints[0][mm[0]];
              const auto& b = keypoints[1][mm[1]];
              p.emplace_back(rgm::FromColmapPixel(a[0]), rgm::FromColmapPixel(a[1]));
              q.emplace_back(rgm::FromColmapPixel(b[0]), rgm::FromColmapPixel(b[1]));
            }
          } else {
            for (const rgm::Correspondence& c : r.matches) {
              p.emplace_back(rgm::FromColmapPixel(c.x1), rgm::FromColmapPixel(c.y1));
              q.emplace_back(rgm::FromColmapPixel(c.x2), rgm::FromColmapPixel(c.y2));
            }
          }
          if (std::getenv("RGM_BENCH_VERBOSE")) {
            std::vector<double> errors;  // of the matches against the true homography
            for (size_t n = 0; n < p.size(); ++n) {
              const cv::Vec3d t = H * cv::Vec3d(p[n].x, p[n].y, 1);
              errors.push_back(std::hypot(t[0] / t[2] - q[n].x, t[1] / t[2] - q[n].y));
            }
            std::sort(errors.begin(), errors.end());
            const auto at = [&](double f) { return errors.empty() ? -1.0 : errors[static_cast<size_t>(f * (errors.size() - 1))]; };
            std::fprintf(stderr, "  support %d%s -> %d (%s, %d inliers%s); match error median %.2f, 90 %% %.2f px\n",
                         r.first_support, r.weak ? " (weak)" : "", r.support,
                         r.aligned_by.empty() ? "first pass" : r.aligned_by.c_str(), r.aligned_inliers,
                         r.searched ? (", search " + std::to_string(r.search_inliers) + " cells").c_str() : "", at(0.5),
                         at(0.9));
          }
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
