// Properties of the network on random weights (trained behaviour is measured
// by benchmarks, not tests).
#include <gtest/gtest.h>

#include <fstream>

#include <filesystem>

#include "network/attention_kernels.h"
#include "network/corr.h"
#include "network/corr_kernels.h"
#include "network/extractor.h"
#include "network/geometry.h"
#include "network/options.h"
#include "network/simd.h"
#include "network/transformer.h"
#include "network/update.h"
#include "network/weights.h"
#include "tests/support/test_util.h"
#include "train/loss.h"
#include "util/logging.h"

namespace rgm {
namespace {

RGMOptions Tiny() { return PresetOptions("tiny"); }

TEST(Geometry, OnePassForwardBackwardMaskEqualsTheTensorPath) {
  // A smooth flow and its reverse, noisy on part of the field (so the check
  // both holds and fails), against ForwardBackwardMask times the inside mask.
  torch::manual_seed(3);
  const int64_t h = 96, w = 128;
  auto coarse = 6.0 * torch::randn({1, 2, 6, 8});
  auto fw = torch::nn::functional::interpolate(
                coarse, torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{h, w})
                            .mode(torch::kBilinear).align_corners(false))[0];
  auto noise = torch::randn({2, h, w}) * (torch::rand({1, h, w}) < 0.4).to(torch::kFloat32) * 3.0;
  auto bw = (-fw + noise).contiguous();
  fw = fw.contiguous();
  const int64_t ref_w = 120, ref_h = 90, tgt_w = 110, tgt_h = 96;
  const auto fb = ForwardBackwardMask(fw.unsqueeze(0), bw.unsqueeze(0), 0.05, 0.5)[0];
  const auto grid = CoordsGrid(1, h, w, fw.options())[0] + fw;
  const auto x = grid[0], y = grid[1];
  auto inside = (x >= -0.5) & (x <= tgt_w - 0.5) & (y >= -0.5) & (y <= tgt_h - 0.5);
  auto ref_ok = torch::zeros({h, w}, torch::kBool);
  ref_ok.slice(0, 0, ref_h).slice(1, 0, ref_w).fill_(true);
  const auto expected = (fb & inside & ref_ok).to(torch::kFloat32);
  const auto fused = ForwardBackwardInsideMask(fw, bw, 0.05, 0.5, ref_w, ref_h, tgt_w, tgt_h);
  const double ones = expected.sum().item<double>();
  EXPECT_GT(ones, 0.2 * h * w);
  EXPECT_LT(ones, 0.8 * h * w);
  EXPECT_LE((fused != expected).sum().item<int64_t>(), 2);  // rounding at the threshold only
}

TEST(Network, OutputShapesAndFiniteness) {
  torch::manual_seed(0);
  MatcherNet net(Tiny());
  const int64_t m = Tiny().SizeMultiple();
  const int64_t h = 2 * m, w = 3 * m;
  auto a = torch::rand({2, 3, h, w}), b = torch::rand({2, 3, h, w});
  const RGMOutput out = net->matcher->forward(a, b, {2, 2, 1}, true, true);
  EXPECT_EQ(out.flow.sizes(), (std::vector<int64_t>{4, 2, h, w}));
  EXPECT_EQ(out.feat_half_ref.sizes(), (std::vector<int64_t>{4, Tiny().feature_dims[2], h / 2, w / 2}));
  // Global init + 2 + 2 + 1 iterations.
  ASSERT_EQ(out.flow_preds.size(), 6u);
  EXPECT_EQ(out.pred_scales, (std::vector<int>{0, 0, 0, 1, 1, 2}));
  for (const auto& f : out.flow_preds) {
    EXPECT_EQ(f.sizes(), out.flow.sizes());
    EXPECT_TRUE(torch::isfinite(f).all().item<bool>());
  }
  auto logits = net->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref, out.feat_half_tgt, out.flow);
  EXPECT_EQ(logits.sizes(), (std::vector<int64_t>{4, 1, h, w}));
}

TEST(Network, ModuleShapesAtOddFeatureSizes) {
  // 1/8 maps of odd size: the pyramid, correlation and local correlation.
  RGMOptions o = Tiny();
  FeaturePyramid pyramid(o);
  auto f = pyramid(torch::rand({1, 3, 8 * 7, 8 * 9}));
  EXPECT_EQ(f.f8.sizes(), (std::vector<int64_t>{1, o.feature_dims[0], 7, 9}));
  EXPECT_EQ(f.f4.sizes(), (std::vector<int64_t>{1, o.feature_dims[1], 14, 18}));
  EXPECT_EQ(f.f2.sizes(), (std::vector<int64_t>{1, o.feature_dims[2], 28, 36}));
  CorrPyramid corr(f.f8, f.f8, 4, 4);
  EXPECT_EQ(corr.Lookup(CoordsGrid(1, 7, 9)).sizes(), (std::vector<int64_t>{1, 4 * 81, 7, 9}));
  EXPECT_EQ(LocalCorrelation(f.f4, f.f4, CoordsGrid(1, 14, 18), 4).sizes(), (std::vector<int64_t>{1, 41, 14, 18}));
  EXPECT_EQ(L1BallSize(2), 13);
}

TEST(Network, SizesNotMultiplesOfTheWindowsAreRefused) {
  MatcherNet net(Tiny());
  auto a = torch::rand({1, 3, 72, 72});
  EXPECT_THROW(net->matcher->forward(a, a, {1, 1, 1}, false), c10::Error);
}

TEST(Network, IterationListsAreParsedAndCheckedInOnePlace) {
  EXPECT_EQ(ParseIterations("4,2,1", "Matcher.iterations"), (std::array<int, 3>{4, 2, 1}));
  EXPECT_EQ(ParseIterations("12,12,0", "x"), (std::array<int, 3>{12, 12, 0}));
  try {
    ParseIterations("3,1", "eval_iterations");
    FAIL() << "two counts accepted";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find("--eval_iterations takes three counts"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ParseIterations("3,-1,1", "Matcher.iterations"), UserError);
  EXPECT_THROW(ParseIterations("3,x,1", "Matcher.iterations"), UserError);
}

TEST(Network, LocalCorrelationKernelMatchesGridSampleReference) {
  torch::manual_seed(1);
  auto a = torch::randn({2, 8, 9, 11}, torch::requires_grad()), b = torch::randn({2, 8, 9, 11}, torch::requires_grad());
  auto coords = CoordsGrid(2, 9, 11) + 2.5 * torch::randn({2, 2, 9, 11});
  auto fast = LocalCorrelation(a, b, coords, 3), ref = LocalCorrelationReference(a, b, coords, 3);
  EXPECT_LT((fast - ref).abs().max().item<float>(), 1e-5);
  auto g = torch::randn_like(fast);
  auto gf = torch::autograd::grad({fast}, {a, b}, {g});
  auto gr = torch::autograd::grad({ref}, {a, b}, {g});
  EXPECT_LT((gf[0] - gr[0]).abs().max().item<float>(), 1e-4);
  EXPECT_LT((gf[1] - gr[1]).abs().max().item<float>(), 1e-4);
}

TEST(Network, CorrelationLookupKernelMatchesGridSampleReference) {
  // The float32 CPU path uses the lookup kernel, float64 the grid_sample one.
  torch::manual_seed(4);
  // (grid_sample cannot serve as the reference on maps of width or height 1.)
  auto fa = torch::randn({2, 16, 12, 16}, torch::requires_grad()), fb = torch::randn({2, 16, 12, 16}, torch::requires_grad());
  auto coords = CoordsGrid(2, 12, 16) + 3.0 * torch::randn({2, 2, 12, 16});
  CorrPyramid fast(fa, fb, 3, 2);
  auto da = fa.detach().to(torch::kFloat64).requires_grad_(), db = fb.detach().to(torch::kFloat64).requires_grad_();
  CorrPyramid ref(da, db, 3, 2);
  auto x = fast.Lookup(coords), y = ref.Lookup(coords.to(torch::kFloat64));
  EXPECT_LT((x.to(torch::kFloat64) - y).abs().max().item<double>(), 1e-4);
  auto g = torch::randn_like(x);
  auto gx = torch::autograd::grad({x}, {fa, fb}, {g});
  auto gy = torch::autograd::grad({y}, {da, db}, {g.to(torch::kFloat64)});
  EXPECT_LT((gx[0].to(torch::kFloat64) - gy[0]).abs().max().item<double>(), 1e-3);
  EXPECT_LT((gx[1].to(torch::kFloat64) - gy[1]).abs().max().item<double>(), 1e-3);
}

TEST(Network, ShiftedWindowMaskSeparatesWrappedRegions) {
  const auto mask = ShiftedWindowMask(8, 8, 2, torch::kCPU);  // windows 4x4, shift 2
  EXPECT_EQ(mask.sizes(), (std::vector<int64_t>{4, 16, 16}));
  EXPECT_EQ(mask.scalar_type(), torch::kBool);
  // The first window holds one region only; the last holds four (2x2 pixels each).
  EXPECT_EQ(mask[0].sum().item<int64_t>(), 0);
  EXPECT_EQ(mask[3].sum().item<int64_t>(), 16 * 12);
  // Symmetric, and a pixel never masks itself.
  EXPECT_TRUE(mask.equal(mask.transpose(1, 2)));
  EXPECT_EQ(mask.diagonal(0, 1, 2).sum().item<int64_t>(), 0);
}

TEST(Network, TheTransformerFromEachImagesFirstSelfAttentionEqualsTheJointPass) {
  // The per-image part (cached with the feature pyramid) computed for each
  // image alone, then the pair's part, against the blocks run as GMFlow runs
  // them: each block's self-attention, then cross-attention to the other
  // image as the block received it.
  torch::NoGradGuard no_grad;
  torch::manual_seed(9);
  const int64_t c = 16, h = 8, w = 12, splits = 2;
  FeatureTransformer t(c, 3, splits, 2);
  auto f0 = torch::randn({1, c, h, w}), f1 = torch::randn({1, c, h, w});
  auto pos = SinePositionEncoding(c, h / splits, w / splits, f0.options()).repeat({1, splits, splits});
  auto x = torch::cat({f0 + pos, f1 + pos}, 0).flatten(2).transpose(1, 2);
  std::vector<std::shared_ptr<TransformerBlockImpl>> blocks;
  for (const auto& m : t->modules(false)) {
    if (auto b = std::dynamic_pointer_cast<TransformerBlockImpl>(m)) blocks.push_back(b);
  }
  ASSERT_EQ(blocks.size(), 3u);
  for (size_t i = 0; i < blocks.size(); ++i) {
    auto swapped = torch::cat({x.slice(0, 1), x.slice(0, 0, 1)}, 0);
    x = blocks[i]->forward(x, swapped, h, w, splits, i % 2 == 1);
  }
  auto reference = x.transpose(1, 2).reshape({2, c, h, w});

  const auto joint = t->forward(f0, f1);
  const auto first = torch::cat({t->FirstSelfAttention(f0), t->FirstSelfAttention(f1)}, 0);
  EXPECT_EQ(first.sizes(), (std::vector<int64_t>{2, h * w, c}));
  const auto cached = t->ForwardFromFirst(f0, f1, first);
  EXPECT_LT((joint.first - reference[0]).abs().max().item<float>(), 1e-5);
  EXPECT_LT((joint.second - reference[1]).abs().max().item<float>(), 1e-5);
  EXPECT_LT((cached.first - reference[0]).abs().max().item<float>(), 1e-5);
  EXPECT_LT((cached.second - reference[1]).abs().max().item<float>(), 1e-5);
  EXPECT_THROW(t->ForwardFromFirst(f0, f1, first.slice(0, 0, 1)), c10::Error);
}

TEST(Network, OnePassGlobalMatchingEqualsTheSoftmaxReference) {
  // Float32 and bfloat16 volumes, rows not a multiple of the vector width
  // (13 x 17), scores spread as trained ones are (peaked rows and flat ones).
  torch::NoGradGuard no_grad;
  torch::manual_seed(12);
  const int64_t h = 13, w = 17, n = h * w;
  auto corr = torch::randn({2, n, n}) * torch::linspace(0.1, 30.0, n).view({1, n, 1});
  for (const auto type : {torch::kFloat32, torch::kBFloat16}) {
    const auto v = corr.to(type);
    const auto ref = GlobalMatchingFlowReference(v, h, w);
    for (const bool scalar : {false, true}) {
      simd::ScalarOnlyForTesting() = scalar;
      const auto fast = GlobalMatchingFlow(v, h, w);
      simd::ScalarOnlyForTesting() = false;
      ASSERT_EQ(fast.sizes(), (std::vector<int64_t>{2, 2, h, w}));
      EXPECT_LT((fast - ref).abs().max().item<float>(), 1e-3) << type << " scalar " << scalar;
    }
  }
  // A row with one clear peak lands on it.
  auto peaked = torch::randn({1, n, n});
  const auto target = torch::randperm(n);
  for (int64_t i = 0; i < n; ++i) peaked[0][i][target[i].item<int64_t>()] = 60.0;
  const auto flow = GlobalMatchingFlow(peaked, h, w);
  const auto grid = CoordsGrid(1, h, w)[0].flatten(1);  // [2, n]
  const auto expected_x = (target % w).to(torch::kFloat32) - grid[0], expected_y = torch::div(target, w, "floor").to(torch::kFloat32) - grid[1];
  EXPECT_LT((flow[0][0].flatten() - expected_x).abs().max().item<float>(), 1e-3);
  EXPECT_LT((flow[0][1].flatten() - expected_y).abs().max().item<float>(), 1e-3);
}

TEST(Network, WindowAttentionWithoutAutogradEqualsTheAutogradPath) {
  // Windows of 8 x 6 and of 5 x 7 pixels (35: not a multiple of the vector
  // width); float32 within rounding, bfloat16 within its precision.
  torch::manual_seed(5);
  for (const auto& [h, w] : std::vector<std::pair<int64_t, int64_t>>{{16, 12}, {10, 14}}) {
    auto q = torch::randn({2, h * w, 8}), k = torch::randn({2, h * w, 8}), v = torch::randn({2, h * w, 8});
    for (const bool shift : {false, true}) {
      const auto with_grad = WindowAttention(q, k, v, h, w, 2, shift);
      torch::NoGradGuard no_grad;
      const auto in_place = WindowAttention(q, k, v, h, w, 2, shift);
      EXPECT_LT((with_grad - in_place).abs().max().item<float>(), 1e-5) << h << "x" << w << " shift " << shift;
      const auto low = WindowAttention(q.to(torch::kBFloat16), k.to(torch::kBFloat16), v.to(torch::kBFloat16), h, w, 2,
                                       shift);
      ASSERT_EQ(low.scalar_type(), torch::kBFloat16);
      EXPECT_LT((with_grad - low.to(torch::kFloat32)).abs().max().item<float>(), 0.05)
          << h << "x" << w << " shift " << shift;
    }
  }
}

TEST(Network, InPlaceSoftmaxEqualsTheMaskedSoftmax) {
  // Rows of 35 (not a multiple of 8), two images of three windows, random
  // regions; scores spread from flat to peaked, and rows of which all but
  // one score are masked (their exponentials far below the maximum).
  torch::manual_seed(21);
  const int64_t windows = 3, n = 35;
  auto scores = torch::randn({2 * windows, n, n}) * torch::linspace(0.1, 40.0, n).view({1, n, 1});
  auto labels = torch::randint(0, 9, {windows, n}).to(torch::kInt8);
  labels[1].fill_(0);
  labels[1][4] = 1;  // token 4 of window 1 sees only itself
  const auto mask = (labels.unsqueeze(2) != labels.unsqueeze(1)).repeat({2, 1, 1});
  for (const bool masked : {false, true}) {
    const auto ref = torch::softmax(masked ? scores.masked_fill(mask, -100.0) : scores, -1);
    for (const auto type : {torch::kFloat32, torch::kBFloat16}) for (const bool scalar : {false, true}) {
      auto fast = scores.to(type).clone();
      simd::ScalarOnlyForTesting() = scalar;
      SoftmaxRowsInPlaceCpu(fast, masked ? labels : torch::Tensor(), -100.0f);
      simd::ScalarOnlyForTesting() = false;
      // bfloat16 against the softmax of the rounded scores.
      const auto rounded = scores.to(type).to(torch::kFloat32);
      const auto reference =
          type == torch::kFloat32 ? ref : torch::softmax(masked ? rounded.masked_fill(mask, -100.0) : rounded, -1);
      const bool exact = type == torch::kFloat32;
      EXPECT_LT((fast.to(torch::kFloat32) - reference).abs().max().item<float>(), exact ? 1e-6 : 4e-3)
          << type << " masked " << masked << " scalar " << scalar;
      EXPECT_LT((fast.to(torch::kFloat32).sum(-1) - 1).abs().max().item<float>(), exact ? 1e-5 : 0.05);
    }
  }
  auto lone = scores.clone();
  lone[4][4][4] = 10.0;
  SoftmaxRowsInPlaceCpu(lone, labels, -100.0f);
  EXPECT_FLOAT_EQ(lone[1][4][4].item<float>(), 1.0f);
  EXPECT_EQ(lone[4][4][3].item<float>(), 0.0f);  // image 2, window 1: exp(-100 - s) is taken as 0
}

TEST(Network, ChannelsLastPyramidWithoutAutogradEqualsTheAutogradPath) {
  // Without autograd a channels-last image keeps its maps channels-last
  // through the instance norms (their statistics taken as sums over pixels);
  // with autograd LibTorch's instance norm runs. Same features either way.
  torch::manual_seed(9);
  FeaturePyramid pyramid(Tiny());
  const auto image = (torch::randn({2, 3, 48, 64}) * 2 + 0.5).contiguous(torch::MemoryFormat::ChannelsLast);
  const FeaturePyramidOutput with_grad = pyramid(image);
  torch::NoGradGuard no_grad;
  const FeaturePyramidOutput fast = pyramid(image);
  EXPECT_TRUE(fast.f2.is_contiguous(torch::MemoryFormat::ChannelsLast));
  const std::vector<std::pair<torch::Tensor, torch::Tensor>> maps = {
      {fast.f8, with_grad.f8}, {fast.f4, with_grad.f4}, {fast.f2, with_grad.f2}};
  for (const auto& [a, b] : maps) {
    ASSERT_EQ(a.sizes(), b.sizes());
    EXPECT_LT((a - b).abs().max().item<float>(), 1e-4 * (1 + b.abs().max().item<float>()));
  }
  // NCHW input takes LibTorch's instance norm without autograd as well.
  const FeaturePyramidOutput plain = pyramid(image.contiguous());
  EXPECT_LT((plain.f8 - with_grad.f8).abs().max().item<float>(), 1e-4 * (1 + with_grad.f8.abs().max().item<float>()));
}

TEST(Network, ConvexUpsamplingWithoutAutogradEqualsTheAutogradPath) {
  // 5 x 7 coarse pixels (borders on every side), masks from flat to peaked,
  // the mask channels-last as the update block's convolutions leave it.
  torch::manual_seed(8);
  const auto flow = torch::randn({2, 2, 5, 7}) * 4;
  const auto mask = (torch::randn({2, 36, 5, 7}) * torch::linspace(0.1, 30.0, 36).view({1, 36, 1, 1}))
                        .contiguous(torch::MemoryFormat::ChannelsLast);
  const auto with_grad = ConvexUpsample2(flow, mask);
  torch::NoGradGuard no_grad;
  for (const bool scalar : {false, true}) {
    simd::ScalarOnlyForTesting() = scalar;
    const auto fast = ConvexUpsample2(flow, mask);
    simd::ScalarOnlyForTesting() = false;
    ASSERT_EQ(fast.sizes(), (std::vector<int64_t>{2, 2, 10, 14}));
    EXPECT_LT((fast - with_grad).abs().max().item<float>(), 1e-4) << "scalar " << scalar;
  }
  // A mask that puts all weight on one neighbour copies twice its flow.
  auto one = torch::full({1, 36, 5, 7}, -50.0);
  for (int s = 0; s < 4; ++s) one[0][1 * 4 + s].fill_(10.0);  // neighbour (dy, dx) = (-1, 0)
  const auto up = ConvexUpsample2(flow.slice(0, 0, 1), one);
  EXPECT_NEAR(up[0][0][4][6].item<float>(), 2 * flow[0][0][1][3].item<float>(), 1e-4);
  EXPECT_NEAR(up[0][1][0][0].item<float>(), 0.0f, 1e-6);  // above the first row: zero padding
}

TEST(Network, GradientsReachEveryMatcherParameter) {
  torch::manual_seed(2);
  MatcherNet net(Tiny());
  const int64_t m = Tiny().SizeMultiple();
  auto a = torch::rand({1, 3, m, 2 * m}), b = torch::rand({1, 3, m, 2 * m});
  auto gt = torch::randn({1, 2, m, 2 * m}) * 3, valid = torch::ones({1, m, 2 * m});
  const RGMOutput out = net->matcher->forward(a, b, {2, 2, 1}, true);
  SequenceLoss(out.flow_preds, gt, valid).backward();
  for (const auto& p : net->matcher->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
}

TEST(Network, FrozenMatcherGetsNoGradientFromTheUncertaintyHead) {
  MatcherNet net(Tiny());
  for (auto& p : net->matcher->parameters()) p.set_requires_grad(false);
  const int64_t m = Tiny().SizeMultiple();
  auto a = torch::rand({1, 3, m, m}), b = torch::rand({1, 3, m, m});
  RGMOutput out;
  {
    torch::NoGradGuard no_grad;
    out = net->matcher->forward(a, b, {1, 1, 1}, false);
  }
  auto logits = net->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref, out.feat_half_tgt, out.flow);
  torch::binary_cross_entropy_with_logits(logits, torch::ones_like(logits)).backward();
  for (const auto& p : net->matcher->parameters()) EXPECT_FALSE(p.grad().defined());
  for (const auto& p : net->uncertainty->parameters()) EXPECT_TRUE(p.grad().defined());
}

TEST(Network, OnTheFlyCorrelationEqualsTheVolume) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(6);
  // Odd sizes: the pooled levels drop a row and a column as the volume's do.
  auto fa = torch::randn({2, 16, 13, 17}), fb = torch::randn({2, 16, 13, 17});
  auto coords = CoordsGrid(2, 13, 17) + 4.0 * torch::randn({2, 2, 13, 17});
  CorrPyramid volume(fa, fb, 4, 3);
  OnTheFlyCorrPyramid fly(fa, fb, 4, 3);
  ASSERT_EQ(fly.Channels(), volume.Channels());
  EXPECT_LT((fly.Lookup(coords) - volume.Lookup(coords)).abs().max().item<float>(), 1e-4);
  auto g1 = GlobalMatchingFlowFromFeatures(fa, fb), g2 = GlobalMatchingFlow(volume.Full(), 13, 17);
  EXPECT_LT((g1 - g2).abs().max().item<float>(), 1e-3);
}

// RAFT's definition: each level average-pools the previous one over the
// target's pixels (CorrPyramid correlates with pooled features instead).
TEST(Network, CorrelationLevelsArePooledVolumes) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(7);
  auto fa = torch::randn({2, 16, 13, 17}), fb = torch::randn({2, 16, 13, 17});
  CorrPyramid corr(fa, fb, 4, 3);
  auto level = corr.Full().reshape({2 * 13 * 17, 1, 13, 17});
  for (int l = 1; l < 4; ++l) {
    level = torch::avg_pool2d(level, 2, 2);
    ASSERT_EQ(corr.Level(l).sizes(), level.sizes()) << "level " << l;
    EXPECT_LT((corr.Level(l) - level).abs().max().item<float>(), 1e-4) << "level " << l;
  }
}

// The lookup kernel's windows, vector and scalar paths, against bilinear
// sampling written out in double: windows inside the map, across its border
// and wholly outside it; window sides under, at and over the vector width.
TEST(Network, WindowLookupMatchesBilinearSampling) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(21);
  const int64_t n = 300, h = 20, w = 30;
  const auto map = torch::randn({n, h, w});
  auto centre = torch::stack({torch::rand({n}) * (w + 16) - 8, torch::rand({n}) * (h + 16) - 8}, 1);
  centre[0][0] = -30, centre[0][1] = 5;  // wholly outside
  const auto sample = [&](const torch::Tensor& m, int64_t q, double x, double y) {
    const double fx = std::floor(x), fy = std::floor(y), ax = x - fx, ay = y - fy;
    double total = 0;
    for (int k = 0; k < 4; ++k) {
      const int64_t cx = static_cast<int64_t>(fx) + (k & 1), cy = static_cast<int64_t>(fy) + (k >> 1);
      if (cx < 0 || cy < 0 || cx >= w || cy >= h) continue;
      total += ((k & 1) ? ax : 1 - ax) * ((k >> 1) ? ay : 1 - ay) * m[q][cy][cx].item<double>();
    }
    return total;
  };
  for (const auto type : {torch::kFloat32, torch::kBFloat16}) {
    const auto m = map.to(type);
    const auto exact = m.to(torch::kFloat64);
    for (const int64_t r : {2, 4, 7}) {
      const int64_t side = 2 * r + 1;
      for (const bool scalar : {false, true}) {
        simd::ScalarOnlyForTesting() = scalar;
        const auto out = WindowLookupCpu(m, centre, r);
        simd::ScalarOnlyForTesting() = false;
        ASSERT_EQ(out.sizes(), (std::vector<int64_t>{n, side * side}));
        ASSERT_EQ(out.scalar_type(), torch::kFloat);
        double worst = 0;
        for (int64_t q = 0; q < n; q += 7) {
          const double cx = centre[q][0].item<double>(), cy = centre[q][1].item<double>();
          for (int64_t j = 0; j < side; ++j) {
            for (int64_t i = 0; i < side; ++i) {
              const double want = sample(exact, q, cx + i - r, cy + j - r);
              worst = std::max(worst, std::abs(out[q][j * side + i].item<double>() - want));
            }
          }
        }
        EXPECT_LT(worst, 1e-5) << type << " radius " << r << " scalar " << scalar;
      }
    }
  }
}

// The bfloat16 volume (CPU inference) looks up and matches globally as the
// float32 one does, to bfloat16's rounding: lookups within 1 % of the values'
// range, global-matching flow within 0.05 px at 1/8.
TEST(Network, BFloat16VolumeLooksUpAsFloat32) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(9);
  auto fa = torch::randn({2, 32, 12, 16}), fb = torch::randn({2, 32, 12, 16});
  const CorrPyramid f32(fa, fb, 4, 3), bf16(fa, fb, 4, 3, true);
  EXPECT_EQ(bf16.Full().scalar_type(), torch::kBFloat16);
  auto coords = CoordsGrid(2, 12, 16, fa.options()) + 3 * torch::rand({2, 2, 12, 16}) - 1.5;
  const auto x = f32.Lookup(coords), y = bf16.Lookup(coords);
  ASSERT_EQ(y.scalar_type(), torch::kFloat);
  ASSERT_EQ(x.sizes(), y.sizes());
  const float range = x.abs().max().item<float>();
  EXPECT_LT((x - y).abs().max().item<float>(), 0.01f * range);
  const auto gx = GlobalMatchingFlow(f32.Full(), 12, 16), gy = GlobalMatchingFlow(bf16.Full(), 12, 16);
  ASSERT_EQ(gy.scalar_type(), torch::kFloat);
  EXPECT_LT((gx - gy).abs().max().item<float>(), 0.05f);
}

TEST(Network, OnTheFlyCorrelationGivesTheSameFlow) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(8);
  MatcherNet net(Tiny());
  net->eval();
  const int64_t m = Tiny().SizeMultiple();
  auto a = torch::rand({1, 3, m, 2 * m}), b = torch::rand({1, 3, m, 2 * m});
  auto x = net->matcher->forward(a, b, {3, 1, 1}, false, true).flow;
  net->matcher->set_max_corr_bytes(0);  // every volume is "too large"
  auto y = net->matcher->forward(a, b, {3, 1, 1}, false, true).flow;
  EXPECT_LT((x - y).abs().max().item<float>(), 1e-3);
}

TEST(Weights, SaveThenLoadGivesIdenticalOutputs) {
  testing::TempDir dir;
  torch::manual_seed(3);
  MatcherNet net(Tiny());
  net->eval();
  SaveMatcherNet(net, dir.File("w.rgmw"), false, {{"note", "test"}});
  std::map<std::string, std::string> meta;
  MatcherNet loaded = LoadMatcherNet(dir.File("w.rgmw"), &meta);
  loaded->eval();
  EXPECT_EQ(meta.at("note"), "test");
  EXPECT_EQ(loaded->options().ToMap(), net->options().ToMap());
  torch::NoGradGuard no_grad;
  const int64_t m = Tiny().SizeMultiple();
  auto a = torch::rand({1, 3, m, m}), b = torch::rand({1, 3, m, m});
  auto x = net->matcher->forward(a, b, {2, 1, 1}, false).flow, y = loaded->matcher->forward(a, b, {2, 1, 1}, false).flow;
  EXPECT_TRUE(torch::equal(x, y));
  // Half precision: close, not equal.
  SaveMatcherNet(net, dir.File("h.rgmw"), true);
  MatcherNet half = LoadMatcherNet(dir.File("h.rgmw"));
  half->eval();
  auto z = half->matcher->forward(a, b, {2, 1, 1}, false).flow;
  EXPECT_LT((x - z).abs().max().item<float>(), 0.5);
}

TEST(Weights, MismatchedWeightsFailWithAClearError) {
  testing::TempDir dir;
  MatcherNet net(Tiny());
  WeightsFile file;
  for (const auto& [k, v] : Tiny().ToMap()) file.meta["option." + k] = v;
  file.tensors = StateOf(*net);
  file.tensors.erase(file.tensors.begin());                               // one missing
  file.tensors.emplace_back("matcher.extra.weight", torch::zeros({2}));   // one unexpected
  for (auto& [name, t] : file.tensors) {
    if (name == "matcher.context8.weight") t = torch::zeros({1, 1, 1, 1});  // one mis-shaped
  }
  WriteWeightsFile(dir.File("bad.rgmw"), file);
  try {
    LoadMatcherNet(dir.File("bad.rgmw"));
    FAIL() << "bad weights loaded";
  } catch (const UserError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("bad.rgmw"), std::string::npos);
    EXPECT_NE(m.find("1 missing"), std::string::npos);
    EXPECT_NE(m.find("matcher.extra.weight"), std::string::npos);
    EXPECT_NE(m.find("matcher.context8.weight"), std::string::npos);
  }
  // A truncated file names the file and the problem.
  std::filesystem::resize_file(dir.File("bad.rgmw"), 100);
  EXPECT_THROW(LoadMatcherNet(dir.File("bad.rgmw")), UserError);
}

// 64 bytes overwritten in the middle of the tensors: refused, naming the
// file and the checksum, never loaded as a silently different network.
TEST(Weights, ADamagedBodyIsRefusedByItsChecksum) {
  testing::TempDir dir;
  MatcherNet net(Tiny());
  SaveMatcherNet(net, dir.File("w.rgmw"));
  const WeightsFile good = ReadWeightsFile(dir.File("w.rgmw"));
  EXPECT_NE(good.checksum, 0u);
  EXPECT_EQ(ChecksumHex(good.checksum).size(), 16u);
  {
    std::fstream f(dir.File("w.rgmw"), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(std::filesystem::file_size(dir.File("w.rgmw")) / 2));
    const std::string zeros(64, '\0');
    f.write(zeros.data(), zeros.size());
  }
  try {
    LoadMatcherNet(dir.File("w.rgmw"));
    FAIL() << "a damaged file loaded";
  } catch (const UserError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("w.rgmw: weights file is corrupt: checksum"), std::string::npos) << m;
  }
  // A folder given as the weights path says so.
  try {
    ReadWeightsFile(dir.path());
    FAIL() << "a folder read as weights";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find("is a folder, not a weights file"), std::string::npos) << e.what();
  }
}

// The shipped model carries its checksum.
TEST(Weights, TheShippedModelHasAChecksum) {
  EXPECT_NE(ReadWeightsFile(std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw").checksum, 0u);
}

}  // namespace
}  // namespace rgm
