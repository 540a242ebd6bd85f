#include "matcher/rgm.h"

#include <optional>

#include "matcher/geometry.h"

namespace nn = torch::nn;

namespace rgm {
namespace {
nn::Conv2d Conv1x1(int in, int out) { return nn::Conv2d(nn::Conv2dOptions(in, out, 1)); }
}  // namespace

RGMImpl::RGMImpl(const RGMOptions& o) : options_(o) {
  o.Check();
  mean_ = register_buffer("mean", torch::tensor({0.485f, 0.456f, 0.406f}).view({1, 3, 1, 1}));
  std_ = register_buffer("std", torch::tensor({0.229f, 0.224f, 0.225f}).view({1, 3, 1, 1}));
  pyramid_ = register_module("pyramid", FeaturePyramid(o));
  transformer8_ = register_module(
      "transformer8", FeatureTransformer(o.feature_dims[0], o.attn_layers[0], o.attn_splits[0], o.ffn_expansion));
  transformer4_ = register_module(
      "transformer4", FeatureTransformer(o.feature_dims[1], o.attn_layers[1], o.attn_splits[1], o.ffn_expansion));
  fuse84_ = register_module("fuse84", Conv1x1(o.feature_dims[0], o.feature_dims[1]));
  hidden_init_ = register_module("hidden_init", Conv1x1(o.feature_dims[0], o.hidden_dims[0]));
  context8_ = register_module("context8", Conv1x1(o.feature_dims[0], o.context_dims[0]));
  context4_ = register_module("context4", Conv1x1(o.feature_dims[1], o.context_dims[1]));
  context2_ = register_module("context2", Conv1x1(o.feature_dims[2], o.context_dims[2]));
  if (o.hidden_dims[1] != o.hidden_dims[0]) {
    hidden84_ = register_module("hidden84", Conv1x1(o.hidden_dims[0], o.hidden_dims[1]));
  }
  if (o.hidden_dims[2] != o.hidden_dims[1]) {
    hidden42_ = register_module("hidden42", Conv1x1(o.hidden_dims[1], o.hidden_dims[2]));
  }
  const int corr8 = o.corr_levels * (2 * o.radii[0] + 1) * (2 * o.radii[0] + 1);
  const int k = o.gru_gate_kernel, f = o.head_factor;
  update8_ = register_module("update8", UpdateBlock(corr8, o.hidden_dims[0], o.context_dims[0], o.motion_dims[0], k,
                                                    f * o.hidden_dims[0], false));
  update4_ = register_module("update4", UpdateBlock(L1BallSize(o.radii[1]), o.hidden_dims[1], o.context_dims[1],
                                                    o.motion_dims[1], k, f * o.hidden_dims[1], false));
  update2_ = register_module("update2", UpdateBlock(L1BallSize(o.radii[2]), o.hidden_dims[2], o.context_dims[2],
                                                    o.motion_dims[2], k, f * o.hidden_dims[2], true));
}

RGMOutput RGMImpl::forward(const torch::Tensor& image0, const torch::Tensor& image1,
                           const std::array<int, 3>& iters, bool all_predictions, bool bidirectional) {
  TORCH_CHECK(image0.dim() == 4 && image0.size(1) == 3 && image0.sizes() == image1.sizes(),
              "RGM: expected two [B,3,H,W] images of one size, got ", image0.sizes(), " and ", image1.sizes());
  const int64_t multiple = options_.SizeMultiple();
  const int64_t b = image0.size(0), H = image0.size(2), W = image0.size(3);
  TORCH_CHECK(H % multiple == 0 && W % multiple == 0, "RGM: H and W must be multiples of ", multiple, ", got ", H,
              "x", W);

  // Feature pyramid of both images in one batch.
  auto images = (torch::cat({image0, image1}, 0) - mean_) / std_;
  FeaturePyramidOutput feats = pyramid_(images);
  auto [f8_0, f8_1] = transformer8_(feats.f8.slice(0, 0, b), feats.f8.slice(0, b));  // [B, D8, H/8, W/8]
  auto f4 = feats.f4 + fuse84_(ResizeBilinear(torch::cat({f8_0, f8_1}, 0), H / 4, W / 4));
  auto [f4_0, f4_1] = transformer4_(f4.slice(0, 0, b), f4.slice(0, b));  // [B, D4, H/4, W/4]
  auto f2_0 = feats.f2.slice(0, 0, b), f2_1 = feats.f2.slice(0, b);      // [B, D2, H/2, W/2]

  // Reference and target per direction.
  auto pick = [&](const torch::Tensor& a, const torch::Tensor& c, bool ref) {
    if (!bidirectional) return ref ? a : c;
    return ref ? torch::cat({a, c}, 0) : torch::cat({c, a}, 0);
  };
  auto ref8 = pick(f8_0, f8_1, true), tgt8 = pick(f8_0, f8_1, false);
  auto ref4 = pick(f4_0, f4_1, true), tgt4 = pick(f4_0, f4_1, false);
  auto ref2 = pick(f2_0, f2_1, true), tgt2 = pick(f2_0, f2_1, false);
  const int64_t bb = ref8.size(0);

  RGMOutput out;
  auto record = [&](const torch::Tensor& full, int scale) {
    out.flow_preds.push_back(full);
    out.pred_scales.push_back(scale);
  };

  // 1/8: all-pairs correlation pyramid (a volume, or on the fly when large).
  const int64_t h8 = H / 8, w8 = W / 8;
  const bool on_the_fly = !torch::GradMode::is_enabled() && !ref8.is_cuda() &&
                          ref8.scalar_type() == torch::kFloat32 && CorrPyramidBytes(bb, h8, w8) > max_corr_bytes_;
  std::optional<CorrPyramid> volume;
  std::optional<OnTheFlyCorrPyramid> fly;
  if (on_the_fly) {
    fly.emplace(ref8, tgt8, options_.corr_levels, options_.radii[0]);
  } else {
    volume.emplace(ref8, tgt8, options_.corr_levels, options_.radii[0]);
  }
  auto lookup = [&](const torch::Tensor& coords) { return fly ? fly->Lookup(coords) : volume->Lookup(coords); };
  auto grid8 = CoordsGrid(bb, h8, w8, ref8.options());
  auto hidden = torch::tanh(hidden_init_(ref8));    // [B', Hd0, H/8, W/8]
  auto context = torch::relu(context8_(ref8));      // [B', Cd0, H/8, W/8]
  torch::Tensor flow;                               // [B', 2, H/8, W/8]
  if (options_.global_init) {
    flow = fly ? GlobalMatchingFlowFromFeatures(ref8, tgt8) : GlobalMatchingFlow(volume->Full(), h8, w8);
    if (all_predictions) record(ResizeFlow(flow, H, W), 0);
  } else {
    flow = torch::zeros({bb, 2, h8, w8}, ref8.options());
  }
  for (int i = 0; i < iters[0]; ++i) {
    flow = flow.detach();
    auto step = update8_(hidden, context, lookup(grid8 + flow), flow);
    hidden = step.hidden;
    flow = flow + step.delta;
    if (all_predictions) record(ResizeFlow(flow, H, W), 0);
  }

  // 1/4: local correlation, hidden state upsampled from 1/8.
  const int64_t h4 = H / 4, w4 = W / 4;
  flow = ResizeFlow(flow.detach(), h4, w4);
  hidden = ResizeBilinear(hidden, h4, w4);
  if (hidden84_) hidden = torch::tanh(hidden84_(hidden));
  context = torch::relu(context4_(ref4));
  auto grid4 = CoordsGrid(bb, h4, w4, ref4.options());
  for (int i = 0; i < iters[1]; ++i) {
    flow = flow.detach();
    auto step = update4_(hidden, context, LocalCorrelation(ref4, tgt4, grid4 + flow, options_.radii[1]), flow);
    hidden = step.hidden;
    flow = flow + step.delta;
    if (all_predictions) record(ResizeFlow(flow, H, W), 1);
  }

  // 1/2: local correlation, then convex upsampling to full resolution.
  const int64_t h2 = H / 2, w2 = W / 2;
  flow = ResizeFlow(flow.detach(), h2, w2);
  hidden = ResizeBilinear(hidden, h2, w2);
  if (hidden42_) hidden = torch::tanh(hidden42_(hidden));
  context = torch::relu(context2_(ref2));
  auto grid2 = CoordsGrid(bb, h2, w2, ref2.options());
  torch::Tensor full;
  for (int i = 0; i < iters[2]; ++i) {
    flow = flow.detach();
    auto step = update2_(hidden, context, LocalCorrelation(ref2, tgt2, grid2 + flow, options_.radii[2]), flow);
    hidden = step.hidden;
    flow = flow + step.delta;
    full = ConvexUpsample2(flow, step.mask);
    if (all_predictions) record(full, 2);
  }
  if (!full.defined()) full = ResizeFlow(flow, H, W);

  out.flow = full;
  out.feat_half_ref = ref2;
  out.feat_half_tgt = tgt2;
  out.image_ref = pick(image0, image1, true);
  out.image_tgt = pick(image0, image1, false);
  return out;
}

}  // namespace rgm
