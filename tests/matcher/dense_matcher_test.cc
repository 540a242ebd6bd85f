#include "matcher/dense_matcher.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "matcher/dense_match_store.h"
#include "matcher/flow_io.h"
#include "matcher/sampling.h"
#include "network/weights.h"
#include "pipeline/match_cache.h"
#include "pipeline/stages.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

// An affine map q = M p + c in original pixels is affine in working pixels
// too, so bilinear resampling recovers it exactly, borders included.
TEST(DenseMatcher, ResizePadUnpadMappingIsExact) {
  const cv::Size size_a(301, 173), size_b(250, 190);
  const cv::Size work_a = WorkingSize(size_a, 128), work_b = WorkingSize(size_b, 128);
  const cv::Size padded = PaddedSize(work_a, work_b, 64);
  EXPECT_EQ(work_a.width, 128);
  EXPECT_EQ(padded.width % 64, 0);
  EXPECT_EQ(padded.height % 64, 0);
  const double m00 = 0.8, m01 = 0.1, m10 = -0.05, m11 = 0.9, c0 = 12.5, c1 = -3.25;
  const double sax = double(work_a.width) / size_a.width, say = double(work_a.height) / size_a.height;
  const double sbx = double(work_b.width) / size_b.width, sby = double(work_b.height) / size_b.height;
  // The flow the network would output at working resolution (garbage in the padding).
  auto flow_work = torch::full({2, padded.height, padded.width}, 1000.0f);
  auto acc = flow_work.accessor<float, 3>();
  for (int y = 0; y < work_a.height; ++y) {
    for (int x = 0; x < work_a.width; ++x) {
      const double px = (x + 0.5) / sax - 0.5, py = (y + 0.5) / say - 0.5;  // original pixel of A
      const double qx = m00 * px + m01 * py + c0, qy = m10 * px + m11 * py + c1;
      acc[0][y][x] = static_cast<float>((qx + 0.5) * sbx - 0.5 - x);
      acc[1][y][x] = static_cast<float>((qy + 0.5) * sby - 0.5 - y);
    }
  }
  cv::Mat flow, cert;
  FlowToOriginal(flow_work, torch::ones({padded.height, padded.width}), size_a, work_a, size_b, work_b, &flow, &cert);
  ASSERT_EQ(flow.size(), size_a);
  double worst = 0;
  for (int y = 0; y < size_a.height; ++y) {
    for (int x = 0; x < size_a.width; ++x) {
      // Border pixels sample clamped coordinates: exclude the outer half pixel.
      const double wx = (x + 0.5) * sax - 0.5, wy = (y + 0.5) * say - 0.5;
      if (wx < 0 || wy < 0 || wx > work_a.width - 1 || wy > work_a.height - 1) continue;
      const cv::Vec2f f = flow.at<cv::Vec2f>(y, x);
      const double ex = m00 * x + m01 * y + c0 - x, ey = m10 * x + m11 * y + c1 - y;
      worst = std::max({worst, std::abs(f[0] - ex), std::abs(f[1] - ey)});
    }
  }
  EXPECT_LT(worst, 2e-3);
}

TEST(DenseMatcher, BatchOfPairsEqualsPairsOneByOne) {
  testing::TempDir dir;
  torch::manual_seed(2);
  MatcherNet net(PresetOptions("tiny"));
  SaveMatcherNet(net, dir.File("tiny.rgmw"));
  DenseMatcherOptions o;
  o.weights_path = dir.File("tiny.rgmw");
  o.max_image_size = 96;
  for (const char* certainty : {"fb", "head"}) {
    o.certainty = ParseChoice(CertaintySourceChoices(), certainty, "Matcher.certainty");
    RGMDenseMatcher matcher(o);
    // Two pairs of one padded size and one of another, grey and colour.
    std::vector<cv::Mat> images;
    for (auto [w, h, c] : std::vector<std::array<int, 3>>{{96, 64, 3}, {96, 64, 3}, {90, 60, 1}, {96, 64, 3}, {64, 96, 3}, {64, 90, 3}}) {
      cv::Mat m(h, w, c == 3 ? CV_8UC3 : CV_8UC1);
      cv::randu(m, 0, 255);
      images.push_back(m);
    }
    std::vector<std::pair<ImageView, ImageView>> pairs = {
        {{"a", images[0]}, {"b", images[1]}}, {{"c", images[4]}, {"d", images[5]}}, {{"e", images[2]}, {"f", images[3]}}};
    const auto batch = matcher.MatchBatch(pairs);
    ASSERT_EQ(batch.size(), 3u);
    for (size_t i = 0; i < pairs.size(); ++i) {
      const DenseMatch one = matcher.Match(pairs[i].first, pairs[i].second);
      EXPECT_EQ(batch[i].flow_ab.size(), pairs[i].first.pixels.size());
      EXPECT_EQ(batch[i].flow_ba.size(), pairs[i].second.pixels.size());
      EXPECT_LT(cv::norm(batch[i].flow_ab, one.flow_ab, cv::NORM_INF), 1e-3) << certainty << " pair " << i;
      EXPECT_LT(cv::norm(batch[i].flow_ba, one.flow_ba, cv::NORM_INF), 1e-3) << certainty << " pair " << i;
      EXPECT_LT(cv::norm(batch[i].certainty_ab, one.certainty_ab, cv::NORM_INF), 1e-3) << certainty << " pair " << i;
    }
  }
}

// Options of a matcher on a randomly initialised tiny network saved in `dir`.
DenseMatcherOptions TinyMatcherOptions(testing::TempDir& dir, int seed) {
  torch::manual_seed(seed);
  MatcherNet net(PresetOptions("tiny"));
  SaveMatcherNet(net, dir.File("tiny.rgmw"));
  DenseMatcherOptions o;
  o.weights_path = dir.File("tiny.rgmw");
  o.max_image_size = 96;
  o.min_overlap = 0;  // a random network's coarse flows are rarely consistent: the check would stop every pair
  return o;
}

// Without full-resolution maps (what anchored keypoints use), the flow and
// certainty looked up at points are those of the full-resolution maps, and
// MakeFullResolution() rebuilds those maps.
TEST(DenseMatcher, WorkingResolutionLookUpsEqualTheFullResolutionMaps) {
  testing::TempDir dir;
  DenseMatcherOptions o = TinyMatcherOptions(dir, 3);
  RGMDenseMatcher matcher(o);
  cv::Mat a(150, 200, CV_8UC3), b(130, 190, CV_8UC3);
  cv::randu(a, 0, 255);
  cv::randu(b, 0, 255);
  const DenseMatch full = matcher.Match({"a", a}, {"b", b});
  matcher.SetFullResolution(false);
  DenseMatch sparse = matcher.Match({"a", a}, {"b", b});
  ASSERT_TRUE(sparse.flow_ab.empty());
  ASSERT_FALSE(sparse.work_flow_ab.empty());
  const FlowField fa = full.ab(), sa = sparse.ab(), fb = full.ba(), sb = sparse.ba();
  EXPECT_EQ(sa.size(), a.size());
  EXPECT_EQ(sb.size(), b.size());
  double worst_flow = 0, worst_certainty = 0, worst_jacobian = 0;
  for (int y = 0; y < a.rows; y += 7) {
    for (int x = 0; x < a.cols; x += 5) {
      const float px = static_cast<float>(x), py = static_cast<float>(y);
      worst_flow = std::max(worst_flow, cv::norm(fa.Flow(px, py) - sa.Flow(px, py), cv::NORM_INF));
      worst_certainty = std::max(worst_certainty, static_cast<double>(std::abs(fa.Certainty(px, py) - sa.Certainty(px, py))));
      worst_jacobian = std::max(worst_jacobian, cv::norm(fa.Jacobian(px, py, 10) - sa.Jacobian(px, py, 10), cv::NORM_INF));
    }
  }
  EXPECT_LT(worst_flow, 1e-3);
  EXPECT_LT(worst_certainty, 1e-5);
  EXPECT_LT(worst_jacobian, 1e-4);
  EXPECT_LT(cv::norm(fb.Flow(33.f, 41.f) - sb.Flow(33.f, 41.f), cv::NORM_INF), 1e-3);
  sparse.MakeFullResolution();
  EXPECT_LT(cv::norm(sparse.flow_ab, full.flow_ab, cv::NORM_INF), 1e-3);
  EXPECT_LT(cv::norm(sparse.flow_ba, full.flow_ba, cv::NORM_INF), 1e-3);
  EXPECT_LT(cv::norm(sparse.certainty_ba, full.certainty_ba, cv::NORM_INF), 1e-5);
}

// The per-image feature cache: an image's pyramid computed once and reused
// in its other pairs gives the flows of computing it every time.
TEST(DenseMatcher, FeatureCacheGivesTheFlowOfNoCache) {
  testing::TempDir dir;
  DenseMatcherOptions o = TinyMatcherOptions(dir, 4);
  RGMDenseMatcher cached(o);
  o.feature_cache_mb = 0;
  RGMDenseMatcher uncached(o);
  std::vector<ImageView> views;
  for (const char* name : {"a", "b", "c"}) {
    cv::Mat m(64, 96, CV_8UC3);
    cv::randu(m, 0, 255);
    views.push_back({name, m});
  }
  for (auto [i, j] : std::vector<std::pair<int, int>>{{0, 1}, {0, 2}, {1, 2}, {2, 0}}) {
    const DenseMatch x = cached.Match(views[i], views[j]), y = uncached.Match(views[i], views[j]);
    EXPECT_LT(cv::norm(x.flow_ab, y.flow_ab, cv::NORM_INF), 1e-3) << i << "-" << j;
    EXPECT_LT(cv::norm(x.flow_ba, y.flow_ba, cv::NORM_INF), 1e-3) << i << "-" << j;
    EXPECT_LT(cv::norm(x.certainty_ab, y.certainty_ab, cv::NORM_INF), 1e-4) << i << "-" << j;
  }
  EXPECT_EQ(cached.feature_cache_hits(), 5);  // every image after its first pair
  EXPECT_EQ(uncached.feature_cache_hits(), 0);
}

// Other pixels under a name the cache has seen are matched afresh (callers
// such as `rgm eval flow --synthetic` name every pair "a", "b").
TEST(DenseMatcher, FeatureCacheDoesNotServeOtherPixelsUnderTheSameName) {
  testing::TempDir dir;
  DenseMatcherOptions o = TinyMatcherOptions(dir, 4);
  RGMDenseMatcher cached(o);
  o.feature_cache_mb = 0;
  RGMDenseMatcher uncached(o);
  cv::Mat a(64, 96, CV_8UC3), b(64, 96, CV_8UC3), c(64, 96, CV_8UC3);
  cv::randu(a, 0, 255);
  cv::randu(b, 0, 255);
  cv::randu(c, 0, 255);
  cached.Match({"a", a}, {"b", b});
  const DenseMatch x = cached.Match({"a", c}, {"b", b}), y = uncached.Match({"a", c}, {"b", b});
  EXPECT_LT(cv::norm(x.flow_ab, y.flow_ab, cv::NORM_INF), 1e-3);
  EXPECT_EQ(cached.feature_cache_hits(), 1);  // b only
}

// The overlap check: a pair whose coarse flows are not consistent enough
// stops after 1/8 with zero certainty everywhere; with the check off the same
// pair gets certain pixels.
TEST(DenseMatcher, OverlapCheckStopsInconsistentPairsWithNoCertainty) {
  testing::TempDir dir;
  DenseMatcherOptions o = TinyMatcherOptions(dir, 5);
  o.precision = Precision::kFloat32;  // the same numbers on every CPU
  cv::Mat a(64, 96, CV_8UC3);
  cv::randu(a, 0, 255);
  RGMDenseMatcher off(o);
  const DenseMatch same = off.Match({"a", a}, {"a2", a});  // an image with itself: consistent flows
  EXPECT_GT(cv::countNonZero(same.certainty_ab > 0), 0);
  o.min_overlap = 0.999;  // no pair of a random network is this consistent
  RGMDenseMatcher strict(o);
  const DenseMatch stopped = strict.Match({"a", a}, {"a2", a});
  EXPECT_EQ(cv::countNonZero(stopped.certainty_ab > 0), 0);
  EXPECT_EQ(cv::countNonZero(stopped.certainty_ba > 0), 0);
  EXPECT_EQ(stopped.flow_ab.size(), a.size());
  o.min_overlap = 1.5;
  EXPECT_THROW({ RGMDenseMatcher bad(o); }, UserError);
}

// Uniform noise, 8-bit colour.
cv::Mat RandomImage(int rows, int cols) {
  cv::Mat m(rows, cols, CV_8UC3);
  cv::randu(m, 0, 255);
  return m;
}

// A randomly initialised tiny network as the contents of a weights file.
WeightsFile TinyWeights(int seed) {
  torch::manual_seed(seed);
  MatcherNet net(PresetOptions("tiny"));
  WeightsFile file;
  WriteOptionsMeta(net->options(), &file.meta);
  file.tensors = StateOf(*net);
  return file;
}

// --Matcher.certainty both: the head's certainty where the forward-backward
// check passes, zero elsewhere.
TEST(DenseMatcher, BothCertaintiesIsTheHeadTimesTheForwardBackwardMask) {
  testing::TempDir dir;
  WriteWeightsFile(dir.File("tiny.rgmw"), TinyWeights(5));
  const cv::Mat a = RandomImage(64, 96), b = RandomImage(64, 96);
  std::map<std::string, DenseMatch> m;
  for (const char* certainty : {"head", "fb", "both"}) {
    DenseMatcherOptions o;
    o.weights_path = dir.File("tiny.rgmw");
    o.max_image_size = 96;
    o.min_overlap = 0;  // a random network: see TinyMatcherOptions
    o.certainty = ParseChoice(CertaintySourceChoices(), certainty, "Matcher.certainty");
    m[certainty] = RGMDenseMatcher(o).Match(a, b);
  }
  const cv::Mat fb = m["fb"].certainty_ab;
  ASSERT_GT(cv::countNonZero(fb), 0);
  ASSERT_LT(cv::countNonZero(fb), static_cast<int>(fb.total())) << "the test needs both outcomes of the check";
  EXPECT_LT(cv::norm(m["both"].certainty_ab, m["head"].certainty_ab.mul(fb), cv::NORM_INF), 1e-5);
  EXPECT_LT(cv::norm(m["both"].certainty_ba, m["head"].certainty_ba.mul(m["fb"].certainty_ba), cv::NORM_INF), 1e-5);
}

// rgm export: optimizer state dropped, eval iterations rewritten, half
// precision half the size and matching within half-precision rounding.
TEST(DenseMatcher, ExportedModelKeepsTheNetworkAndTakesNewIterations) {
  testing::TempDir dir;
  WeightsFile checkpoint = TinyWeights(3);
  checkpoint.meta["train.stage"] = "matching";
  checkpoint.meta["optim.lr"] = "0.1";
  checkpoint.tensors.emplace_back("optim.matcher.fnet.conv.exp_avg", torch::zeros({4}));
  WriteWeightsFile(dir.File("checkpoint.rgmw"), checkpoint);
  auto r = testing::RunRgm("export --input_path " + dir.File("checkpoint.rgmw") + " --output_path " +
                           dir.File("half.rgmw") + " --eval_iterations 3,1,0 --half 1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const WeightsFile half = ReadWeightsFile(dir.File("half.rgmw"));
  EXPECT_EQ(half.meta.count("optim.lr"), 0u);
  for (const auto& t : half.tensors) EXPECT_NE(t.first.rfind("optim.", 0), 0u) << t.first;
  EXPECT_EQ(half.meta.at("train.stage"), "matching");
  EXPECT_EQ(half.meta.at("option.eval_iters"), "3,1,0");
  EXPECT_LT(fs::file_size(dir.File("half.rgmw")), 0.6 * fs::file_size(dir.File("checkpoint.rgmw")));

  DenseMatcherOptions o;
  o.max_image_size = 96;
  o.certainty = CertaintySource::kForwardBackward;
  o.weights_path = dir.File("half.rgmw");
  RGMDenseMatcher exported(o);
  EXPECT_EQ(exported.iterations(), (std::array<int, 3>{3, 1, 0}));
  o.weights_path = dir.File("checkpoint.rgmw");
  o.iterations = "3,1,0";
  RGMDenseMatcher original(o);
  const cv::Mat a = RandomImage(64, 96), b = RandomImage(64, 96);
  const DenseMatch ma = exported.Match(a, b), mb = original.Match(a, b);
  const double range = cv::norm(mb.flow_ab, cv::NORM_INF);
  EXPECT_LT(cv::norm(ma.flow_ab, mb.flow_ab, cv::NORM_INF), 0.05 * range + 0.05);

  r = testing::RunRgm("export --input_path " + dir.File("checkpoint.rgmw") + " --output_path " +
                      dir.File("bad.rgmw") + " --eval_iterations 3,1");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--eval_iterations takes three counts"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir.File("bad.rgmw")));
}

// What keys caches and shards: the same on another machine (threads) and
// for a copy of the model elsewhere; different wherever the matches differ.
TEST(DenseMatcher, FingerprintLeavesOutThreadsAndPathsButNotWhatChangesMatches) {
  testing::TempDir dir;
  const std::string shipped = std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw";
  fs::create_directories(dir.File("clone/models"));
  fs::copy_file(shipped, dir.File("clone/models/rgm_small.rgmw"));
  DenseMatcherOptions o;
  o.weights_path = shipped;
  o.max_image_size = 128;
  o.threads = 1;
  o.precision = Precision::kFloat32;
  const RGMDenseMatcher one(o);
  const std::string fingerprint = one.Fingerprint(), description = one.Describe();
  EXPECT_EQ(fingerprint.find("rgm_small"), std::string::npos) << fingerprint;
  EXPECT_EQ(fingerprint.find("thread"), std::string::npos) << fingerprint;
  EXPECT_NE(fingerprint.find("model=" + ChecksumHex(ReadWeightsFile(shipped).content_hash)), std::string::npos) << fingerprint;
  o.threads = 2;
  o.weights_path = dir.File("clone/models/rgm_small.rgmw");
  o.feature_cache_mb = 7;
  o.max_corr_mb = 64;
  const RGMDenseMatcher moved(o);
  EXPECT_EQ(moved.Fingerprint(), fingerprint);
  EXPECT_NE(moved.Describe(), description);
  // The legacy form of both descriptions (old caches) is the same too.
  EXPECT_FALSE(LegacyResultPart(description + " | anchors n=4000").empty()) << description;
  EXPECT_EQ(LegacyResultPart(moved.Describe() + " | anchors n=4000"), LegacyResultPart(description + " | anchors n=4000"));
  EXPECT_EQ(LegacyResultPart(fingerprint + " | anchors n=4000"), "");
  o.max_image_size = 160;
  EXPECT_NE(RGMDenseMatcher(o).Fingerprint(), fingerprint);
  o.max_image_size = 128;
  o.iterations = "3,3,1";
  EXPECT_NE(RGMDenseMatcher(o).Fingerprint(), fingerprint);
  o.iterations = "";
  o.certainty = CertaintySource::kBoth;
  EXPECT_NE(RGMDenseMatcher(o).Fingerprint(), fingerprint);
  o.certainty = CertaintySource::kAuto;
  // Precision: a chosen one is kept; auto adopts what a workspace recorded.
  o.precision = Precision::kBfloat16;
  RGMDenseMatcher bf16(o);
  EXPECT_NE(bf16.Fingerprint(), fingerprint);
  EXPECT_EQ(bf16.PrecisionName(), "bfloat16");
  EXPECT_FALSE(bf16.AdoptPrecision("float32"));
  EXPECT_EQ(bf16.PrecisionName(), "bfloat16");
  o.precision = Precision::kAuto;
  RGMDenseMatcher automatic(o);
  EXPECT_TRUE(automatic.AdoptPrecision("float32"));
  EXPECT_EQ(automatic.Fingerprint(), fingerprint);
  EXPECT_TRUE(automatic.AdoptPrecision("bfloat16"));
  EXPECT_EQ(automatic.Fingerprint(), bf16.Fingerprint());
  EXPECT_FALSE(automatic.AdoptPrecision("float16"));
  // Mixed: bfloat16 but the refinement, its own matches; auto adopts it too.
  o.precision = Precision::kMixed;
  RGMDenseMatcher mixed(o);
  EXPECT_EQ(mixed.PrecisionName(), "mixed");
  EXPECT_NE(mixed.Fingerprint(), bf16.Fingerprint());
  EXPECT_FALSE(mixed.AdoptPrecision("bfloat16"));
  EXPECT_TRUE(automatic.AdoptPrecision("mixed"));
  EXPECT_EQ(automatic.Fingerprint(), mixed.Fingerprint());
  EXPECT_TRUE(automatic.AdoptPrecision("bfloat16"));
  EXPECT_EQ(automatic.Fingerprint(), bf16.Fingerprint());
}

TEST(DenseMatcher, MatchesRefinedAtFullResolutionSkipTheHalfScaleUnlessTold) {
  // The match stage refines anchored keypoints at full resolution: the
  // model's iterations, none at 1/2; sampled keypoints or no refinement keep
  // all of them, and --Matcher.iterations always wins.
  MatchStageOptions stage;
  DenseMatcherOptions o;
  o.weights_path = std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw";
  const std::array<int, 3> model = RGMDenseMatcher(o).iterations();
  ASSERT_GT(model[2], 0);
  const auto iterations = [](const DenseMatcherOptions& m) { return RGMDenseMatcher(m).iterations(); };
  EXPECT_EQ(iterations(MatcherOptionsFor(stage, o)), (std::array<int, 3>{model[0], model[1], 0}));
  DenseMatcherOptions told = o;
  told.iterations = "3,2,1";
  EXPECT_EQ(iterations(MatcherOptionsFor(stage, told)), (std::array<int, 3>{3, 2, 1}));
  stage.keypoints = KeypointSource::kSampled;
  EXPECT_EQ(iterations(MatcherOptionsFor(stage, o)), model);
  stage.keypoints = KeypointSource::kAnchored;
  stage.refinement.enabled = false;
  EXPECT_EQ(iterations(MatcherOptionsFor(stage, o)), model);
}

// Mixed precision matches as float32 does, to bfloat16's rounding, and its
// refinement runs in float32 (a different flow from all-bfloat16 at the last bits).
TEST(DenseMatcher, MixedPrecisionMatchesAsFloat32Does) {
  DenseMatcherOptions o;
  o.weights_path = std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw";
  o.max_image_size = 128;
  o.certainty = CertaintySource::kForwardBackward;
  o.min_overlap = 0;
  const cv::Mat a = RandomImage(96, 128);
  cv::Mat b;
  cv::warpAffine(a, b, cv::getRotationMatrix2D({64.0f, 48.0f}, 4.0, 1.05), a.size(), cv::INTER_LINEAR,
                 cv::BORDER_REFLECT);
  std::map<std::string, DenseMatch> m;
  for (const auto p : {Precision::kFloat32, Precision::kBfloat16, Precision::kMixed}) {
    o.precision = p;
    RGMDenseMatcher matcher(o);
    m[matcher.PrecisionName()] = matcher.Match(a, b);
  }
  const double range = cv::norm(m["float32"].flow_ab, cv::NORM_INF);
  EXPECT_LT(cv::norm(m["mixed"].flow_ab, m["float32"].flow_ab, cv::NORM_L1) / m["float32"].flow_ab.total(),
            0.02 * range + 0.05);
  EXPECT_GT(cv::norm(m["mixed"].flow_ab, m["bfloat16"].flow_ab, cv::NORM_INF), 0.0);
}

// A matcher whose every answer is its own, to see that a wrapper passes each on.
TEST(DenseMatcher, EvalFlowWritesTheMeasuredFlowAndAPicture) {
  testing::TempDir dir;
  WriteWeightsFile(dir.File("tiny.rgmw"), TinyWeights(4));
  const cv::Mat a = RandomImage(64, 96), b = RandomImage(64, 96);
  ASSERT_TRUE(cv::imwrite(dir.File("a.png"), a));
  ASSERT_TRUE(cv::imwrite(dir.File("b.png"), b));
  {
    cv::FileStorage h(dir.File("H.xml"), cv::FileStorage::WRITE);
    h << "H" << cv::Mat(cv::Matx33d(1, 0, 3, 0, 1, 2, 0, 0, 1));
  }
  const auto r = testing::RunRgm("eval flow --image1 " + dir.File("a.png") + " --image2 " + dir.File("b.png") +
                                 " --homography " + dir.File("H.xml") + " --Matcher.weights_path " +
                                 dir.File("tiny.rgmw") + " --Matcher.max_image_size 96 --output_path " +
                                 dir.File("out"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("a.png  AEPE"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("certainty: "), std::string::npos) << r.output;
  const cv::Mat flow = ReadFlo(dir.File("out/a.flo"));
  ASSERT_EQ(flow.size(), a.size());
  DenseMatcherOptions o;
  o.max_image_size = 96;
  o.weights_path = dir.File("tiny.rgmw");
  RGMDenseMatcher matcher(o);
  EXPECT_LT(cv::norm(flow, matcher.Match(a, b).flow_ab, cv::NORM_INF), 1e-3) << "the .flo is the measured flow";
  const cv::Mat picture = cv::imread(dir.File("out/a.png"));
  EXPECT_EQ(picture.size(), cv::Size(3 * 96, 2 * 64));
}

}  // namespace
}  // namespace rgm
