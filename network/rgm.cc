#include "network/rgm.h"

#include <optional>
#include <tuple>

#include "network/geometry.h"
#include "network/precision.h"
#include "util/profile.h"

namespace nn = torch::nn;

namespace rgm {
namespace {
nn::Conv2d Conv1x1(int in, int out) { return nn::Conv2d(nn::Conv2dOptions(in, out, 1)); }
torch::Tensor Float32(const torch::Tensor& t) { return t.scalar_type() == torch::kFloat32 ? t : t.to(torch::kFloat32); }

// The 1/8 all-pairs correlation: a volume (bfloat16 in bfloat16 inference,
// measured on the flow sets: BENCHMARKS.md), or computed on the fly (float32)
// where the volume would take more than `max_bytes` (CPU inference). The
// bound counts the volume's own element size: a bfloat16 volume takes half
// the bytes of a float32 one (counted as float32, the 576 x 576 canvas of an
// aligned pair, 286 MiB, went on the fly: 370-410 ms of global matching a
// pair against 15 ms, BENCHMARKS.md issue 47).
struct Correlation8 {
  Correlation8(const torch::Tensor& ref8, const torch::Tensor& tgt8, int levels, int radius, int64_t max_bytes,
               bool low) {
    const bool low_volume = low && !torch::GradMode::is_enabled();
    const bool on_the_fly =
        !torch::GradMode::is_enabled() && !ref8.is_cuda() && ref8.scalar_type() == torch::kFloat32 &&
        CorrPyramidBytes(ref8.size(0), ref8.size(2), ref8.size(3), low_volume ? 2 : 4) > max_bytes;
    if (on_the_fly) fly.emplace(ref8, tgt8, levels, radius);
    else volume.emplace(ref8, tgt8, levels, radius, low_volume);
  }
  torch::Tensor Lookup(const torch::Tensor& coords) const { return fly ? fly->Lookup(coords) : volume->Lookup(coords); }

  std::optional<CorrPyramid> volume;
  std::optional<OnTheFlyCorrPyramid> fly;
};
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
  const int64_t multiple = options_.SizeMultiple(), H = image0.size(2), W = image0.size(3);
  TORCH_CHECK(H % multiple == 0 && W % multiple == 0, "RGM: H and W must be multiples of ", multiple, ", got ", H,
              "x", W);
  // Feature pyramid of both images in one batch.
  return forward(image0, image1, Features(torch::cat({image0, image1}, 0)), iters, all_predictions, bidirectional);
}

bool RGMImpl::LowPrecision(const torch::Tensor& like) const {
  return bfloat16_ && !like.is_cuda();
}

FeaturePyramidOutput RGMImpl::Features(const torch::Tensor& images) {
  ProfileScope section("./1 pyramid");
  const bool low = LowPrecision(images);
  // The pyramid stays bfloat16 under mixed precision: oneDNN's float32
  // kernels of its 1x1 convolutions sum in an order that depends on the
  // thread count, and the shards of one workspace must match alike on nodes
  // of any size (BENCHMARKS.md).
  CpuBfloat16Scope scope(low);
  auto x = (images - mean_) / std_;
  FeaturePyramidOutput out = pyramid_(low ? x.contiguous(torch::MemoryFormat::ChannelsLast) : x);
  ProfileScope attention("./first self-attention 1-8");
  out.first8 = transformer8_->FirstSelfAttention(out.f8);
  return out;
}

UpdateBlockImpl::Output RGMImpl::Update(UpdateBlock& block, const torch::Tensor& hidden, const torch::Tensor& context,
                                        const torch::Tensor& corr, const torch::Tensor& flow, bool low) {
  // oneDNN's bfloat16 convolutions are several times faster channels-last;
  // float32 refinement (mixed precision) is channels-last too.
  const bool f32 = low && Float32Refinement();
  CpuBfloat16Scope scope(low && !f32);
  const auto cl = [&](const torch::Tensor& t) {
    return low ? (f32 ? t.to(torch::kFloat32) : t).contiguous(torch::MemoryFormat::ChannelsLast) : t;
  };
  auto step = block(cl(hidden), cl(context), cl(corr), cl(flow));
  step.delta = Float32(step.delta);
  if (step.mask.defined()) step.mask = Float32(step.mask);
  return step;
}

torch::Tensor RGMImpl::Convolve(torch::nn::Conv2d& layer, const torch::Tensor& x, bool low) {
  if (low && Float32Refinement()) return layer(x.to(torch::kFloat32).contiguous(torch::MemoryFormat::ChannelsLast));
  CpuBfloat16Scope scope(low);
  return layer(x);
}

bool RGMImpl::Float32Refinement() const { return float32_refinement_ && !torch::GradMode::is_enabled(); }

bool RGMImpl::TooLittleOverlap(const torch::Tensor& flow8, int64_t b) const {
  auto ab = flow8.slice(0, 0, b), ba = flow8.slice(0, b);
  auto consistent = torch::cat({ForwardBackwardMask(ab, ba, 0.05, 0.5), ForwardBackwardMask(ba, ab, 0.05, 0.5)}, 0);
  return consistent.to(torch::kFloat32).flatten(1).mean(1).max().item<double>() < min_overlap_;
}

std::pair<torch::Tensor, torch::Tensor> RGMImpl::Attend8(const FeaturePyramidOutput& feats, int64_t b, bool low,
                                                         std::optional<ProfileScope>* section) {
  CpuBfloat16Scope scope(low);
  section->emplace("./2 transformer 1-8");
  const torch::Tensor f0 = feats.f8.slice(0, 0, b), f1 = feats.f8.slice(0, b);
  if (!feats.first8.defined()) return transformer8_(f0, f1);
  return transformer8_->ForwardFromFirst(f0, f1, feats.first8);  // [B, D8, H/8, W/8]
}

std::pair<torch::Tensor, torch::Tensor> RGMImpl::Attend4(const FeaturePyramidOutput& feats,
                                                         const std::pair<torch::Tensor, torch::Tensor>& f8, int64_t b,
                                                         int64_t H, int64_t W, bool low,
                                                         std::optional<ProfileScope>* section) {
  CpuBfloat16Scope scope(low);
  section->emplace("./3 transformer 1-4");
  auto f4 = feats.f4 + fuse84_(ResizeBilinear(torch::cat({f8.first, f8.second}, 0), H / 4, W / 4));
  return transformer4_(f4.slice(0, 0, b), f4.slice(0, b));  // [B, D4, H/4, W/4]
}

torch::Tensor RGMImpl::RefineScale(Cascade* c, UpdateBlock& block, int iterations, int scale,
                                   const Correlate& correlate, const std::array<const char*, 3>* profile) {
  const int64_t h = c->flow.size(2), w = c->flow.size(3);
  const auto grid = CoordsGrid(c->flow.size(0), h, w, c->flow.options());
  torch::Tensor full;
  for (int i = 0; i < iterations; ++i) {
    c->flow = c->flow.detach();
    std::optional<ProfileScope> part;
    if (profile) part.emplace((*profile)[0]);
    const auto corr = correlate(grid + c->flow);
    if (profile) part.emplace((*profile)[1]);
    auto step = Update(block, c->hidden, c->context, corr, c->flow, c->low);
    c->hidden = step.hidden;
    c->flow = c->flow + step.delta;
    if (!c->record && !(scale == 2 && i + 1 == iterations)) continue;
    if (profile) part.emplace((*profile)[2]);
    full = scale == 2 ? ConvexUpsample2(c->flow, step.mask) : ResizeFlow(c->flow, c->H, c->W);
    if (c->record) {
      c->record->flow_preds.push_back(full);
      c->record->pred_scales.push_back(scale);
    }
  }
  return full;
}

RGMImpl::Cascade RGMImpl::Coarse(const torch::Tensor& ref8, const torch::Tensor& tgt8, int iterations, int64_t H,
                                 int64_t W, bool low, RGMOutput* record, std::optional<ProfileScope>* section) {
  section->emplace("./4 correlation and global matching 1-8");
  const int64_t h8 = H / 8, w8 = W / 8;
  Cascade c;
  c.H = H;
  c.W = W;
  c.low = low;
  c.record = record;
  std::optional<ProfileScope> part("./all-pairs volume");
  const Correlation8 corr8(ref8, tgt8, options_.corr_levels, options_.radii[0], max_corr_bytes_, low);
  part.emplace("./hidden and context");
  c.hidden = torch::tanh(Convolve(hidden_init_, ref8, low));  // [B', Hd0, H/8, W/8]
  c.context = torch::relu(Convolve(context8_, ref8, low));     // [B', Cd0, H/8, W/8]
  part.reset();
  if (options_.global_init) {
    ProfileScope global("./global matching");
    c.flow = corr8.fly ? GlobalMatchingFlowFromFeatures(ref8, tgt8) : GlobalMatchingFlow(corr8.volume->Full(), h8, w8);
    if (record) {
      record->flow_preds.push_back(ResizeFlow(c.flow, H, W));
      record->pred_scales.push_back(0);
    }
  } else {
    c.flow = torch::zeros({ref8.size(0), 2, h8, w8}, ref8.options());  // [B', 2, H/8, W/8]
  }
  section->emplace("./5 refinement 1-8");
  RefineScale(&c, update8_, iterations, 0, [&](const torch::Tensor& coords) { return corr8.Lookup(coords); }, nullptr);
  return c;
}

torch::Tensor RGMImpl::Fine(Cascade* c, const std::array<torch::Tensor, 2>& ref, const std::array<torch::Tensor, 2>& tgt,
                            const std::array<int, 3>& iters, std::optional<ProfileScope>* section) {
  static const std::array<const char*, 3> kHalfScaleParts = {"./local correlation", "./update", "./upsampling"};
  torch::Tensor full;
  for (int s = 1; s <= 2; ++s) {
    // No iterations at 1/2 (matches refined at full resolution): its hidden
    // state and context would be thrown away, so the 1/4 flow goes straight
    // to full resolution.
    if (s == 2 && iters[2] == 0 && !c->record) break;
    section->emplace(s == 1 ? "./6 refinement 1-4" : "./7 refinement 1-2");
    const int64_t h = s == 1 ? c->H / 4 : c->H / 2, w = s == 1 ? c->W / 4 : c->W / 2;
    const torch::Tensor& r = ref[s - 1];
    const torch::Tensor& t = tgt[s - 1];
    c->flow = ResizeFlow(c->flow.detach(), h, w);
    c->hidden = ResizeBilinear(Float32(c->hidden), h, w);
    torch::nn::Conv2d& from_coarser = s == 1 ? hidden84_ : hidden42_;
    if (from_coarser) c->hidden = torch::tanh(Convolve(from_coarser, c->hidden, c->low));
    c->context = torch::relu(Convolve(s == 1 ? context4_ : context2_, r, c->low));
    full = RefineScale(
        c, s == 1 ? update4_ : update2_, iters[s], s,
        [&](const torch::Tensor& coords) { return LocalCorrelation(r, t, coords, options_.radii[s]); },
        s == 2 ? &kHalfScaleParts : nullptr);
  }
  return full.defined() ? full : ResizeFlow(c->flow, c->H, c->W);
}

RGMOutput RGMImpl::forward(const torch::Tensor& image0, const torch::Tensor& image1, const FeaturePyramidOutput& feats,
                           const std::array<int, 3>& iters, bool all_predictions, bool bidirectional) {
  const int64_t b = image0.size(0), H = image0.size(2), W = image0.size(3);
  TORCH_CHECK(feats.f8.size(0) == 2 * b && feats.f8.size(2) * 8 == H && feats.f8.size(3) * 8 == W,
              "RGM: the feature pyramid does not belong to these images");
  // bfloat16 for the convolutions, linear layers and attention (inference on
  // CPUs that have it); flows, coordinates and correlations stay float32.
  const bool low = LowPrecision(image0);
  const auto f32 = Float32;
  std::optional<ProfileScope> section;
  const std::pair<torch::Tensor, torch::Tensor> attended8 = Attend8(feats, b, low, &section);
  // Reference and target per direction.
  const auto pick = [&](const torch::Tensor& a, const torch::Tensor& c, bool ref) {
    return bidirectional ? (ref ? torch::cat({a, c}, 0) : torch::cat({c, a}, 0)) : (ref ? a : c);
  };
  const torch::Tensor f8_0 = f32(attended8.first), f8_1 = f32(attended8.second);
  // The 1/2 features go in as they are: [B, D2, H/2, W/2] each.
  const torch::Tensor f2_0 = f32(feats.f2.slice(0, 0, b)), f2_1 = f32(feats.f2.slice(0, b));
  const torch::Tensor ref2 = pick(f2_0, f2_1, true), tgt2 = pick(f2_0, f2_1, false);

  RGMOutput out;
  out.feat_half_ref = ref2;
  out.feat_half_tgt = tgt2;
  out.image_ref = pick(image0, image1, true);
  out.image_tgt = pick(image0, image1, false);
  Cascade cascade = Coarse(pick(f8_0, f8_1, true), pick(f8_0, f8_1, false), iters[0], H, W, low,
                           all_predictions ? &out : nullptr, &section);

  // Overlap check (inference, both directions).
  if (min_overlap_ > 0 && bidirectional && !torch::GradMode::is_enabled() && TooLittleOverlap(cascade.flow, b)) {
    ProfileScope part("./stopped here (no overlap)");
    out.stopped_early = true;
    out.flow = ResizeFlow(cascade.flow, H, W);
    return out;
  }

  // The 1/4 attention, for the pairs that go on.
  const std::pair<torch::Tensor, torch::Tensor> attended4 = Attend4(feats, attended8, b, H, W, low, &section);
  const torch::Tensor f4_0 = f32(attended4.first), f4_1 = f32(attended4.second);
  out.flow = Fine(&cascade, {pick(f4_0, f4_1, true), ref2}, {pick(f4_0, f4_1, false), tgt2}, iters, &section);
  return out;
}

}  // namespace rgm
