// The RGM matching network: feature pyramid -> transformers at 1/8 and 1/4 ->
// cascaded GRU refinement at 1/8 (all-pairs correlation pyramid), 1/4 and 1/2
// (local correlation over the L1 ball) with the hidden state carried from
// scale to scale by bilinear upsampling -> convex upsampling to full
// resolution.
#pragma once

#include <torch/torch.h>

#include <array>
#include <functional>
#include <optional>
#include <vector>

#include "network/corr.h"
#include "network/extractor.h"
#include "network/options.h"
#include "network/transformer.h"
#include "network/update.h"
#include "util/profile.h"

namespace rgm {

struct RGMOutput {
  // Full-resolution flow of every prediction, in order (the global-matching
  // initialisation, then every iteration at 1/8, 1/4, 1/2); filled only when
  // asked for (training).
  std::vector<torch::Tensor> flow_preds;  // each [B', 2, H, W]
  // Scale (0, 1, 2 for 1/8, 1/4, 1/2) of every entry of flow_preds.
  std::vector<int> pred_scales;
  torch::Tensor flow;           // [B', 2, H, W] final flow, reference -> target
  torch::Tensor feat_half_ref;  // [B', D2, H/2, W/2] 1/2-scale features of the reference
  torch::Tensor feat_half_tgt;  // [B', D2, H/2, W/2] and of the target
  torch::Tensor image_ref;      // [B', 3, H, W] the inputs, per direction (0..1)
  torch::Tensor image_tgt;
  // The overlap check stopped the pairs after 1/8 (flow: the 1/8 flow
  // upsampled; a matcher should report no matches).
  bool stopped_early = false;
};

class RGMImpl : public torch::nn::Module {
 public:
  explicit RGMImpl(const RGMOptions& options);

  // image0, image1: [B, 3, H, W] RGB in [0, 1], H and W multiples of
  // options.SizeMultiple(). iters: refinement iterations per scale.
  // bidirectional: the output batch is 2B, the first B for 0 -> 1, then the
  // B for 1 -> 0 (features and attention are computed once).
  RGMOutput forward(const torch::Tensor& image0, const torch::Tensor& image1,
                    const std::array<int, 3>& iters, bool all_predictions, bool bidirectional = false);

  // The same from feature pyramids computed beforehand by Features() (the
  // per-image part, reusable across pairs): feats holds image0's batch, then
  // image1's.
  RGMOutput forward(const torch::Tensor& image0, const torch::Tensor& image1, const FeaturePyramidOutput& feats,
                    const std::array<int, 3>& iters, bool all_predictions, bool bidirectional = false);
  // The feature pyramid of images [B, 3, H, W] (RGB in [0, 1]): what depends
  // on one image alone. bfloat16 when the network runs in it.
  FeaturePyramidOutput Features(const torch::Tensor& images);

  const RGMOptions& options() const { return options_; }
  // Without gradients on CPU, an all-pairs volume larger than this is not
  // built: the 1/8 lookups and global matching run on the fly instead
  // (same values, O(HW) memory). Not a trained option: a run-time one.
  void set_max_corr_bytes(int64_t bytes) { max_corr_bytes_ = bytes; }
  // On CPU: convolutions, linear layers and attention in bfloat16
  // (network/precision.h), for inference and for training (autocast casts
  // the gradients back to the float32 weights). A run-time option.
  void set_bfloat16(bool on) { bfloat16_ = on; }
  bool bfloat16() const { return bfloat16_; }
  // With bfloat16 on: the GRU refinement (update blocks, hidden-state and
  // context convolutions) in float32, channels-last, at inference; the
  // pyramid, linear layers and attention stay bfloat16
  // (--Matcher.precision mixed). A run-time option.
  void set_float32_refinement(bool on) { float32_refinement_ = on; }
  bool float32_refinement() const { return float32_refinement_; }
  // Inference with both directions: stop after the 1/8 scale when, in every
  // pair, fewer than this fraction of 1/8 pixels pass the forward-backward
  // check (images that do not overlap). 0: never. A run-time option.
  void set_min_overlap(double fraction) { min_overlap_ = fraction; }

 private:
  RGMOptions options_;
  int64_t max_corr_bytes_ = int64_t{256} << 20;
  bool bfloat16_ = false;
  bool float32_refinement_ = false;
  double min_overlap_ = 0;
  bool LowPrecision(const torch::Tensor& like) const;
  // Mixed precision at inference: the refinement's layers in float32.
  bool Float32Refinement() const;
  // One refinement step of `block` under the network's precision; the flow
  // update and the upsampling mask come back as float32.
  UpdateBlockImpl::Output Update(UpdateBlock& block, const torch::Tensor& hidden, const torch::Tensor& context,
                                 const torch::Tensor& corr, const torch::Tensor& flow, bool low);
  torch::Tensor Convolve(torch::nn::Conv2d& layer, const torch::Tensor& x, bool low);
  // Whether fewer than min_overlap of the 1/8 pixels of every pair pass the
  // forward-backward check in both directions (`flow8`: both directions of
  // `b` pairs): the pair stops at 1/8.
  bool TooLittleOverlap(const torch::Tensor& flow8, int64_t b) const;
  // Self and cross attention of the two images at 1/8, then at 1/4 (whose
  // input is fused with the 1/8 output): both as the transformers give them
  // (bfloat16 where `low`). The 1/4 attention waits until a pair has passed
  // the overlap check.
  std::pair<torch::Tensor, torch::Tensor> Attend8(const FeaturePyramidOutput& feats, int64_t b, bool low,
                                                  std::optional<ProfileScope>* section);
  std::pair<torch::Tensor, torch::Tensor> Attend4(const FeaturePyramidOutput& feats,
                                                  const std::pair<torch::Tensor, torch::Tensor>& f8, int64_t b,
                                                  int64_t H, int64_t W, bool low, std::optional<ProfileScope>* section);
  // The GRU cascade's state, carried from scale to scale.
  struct Cascade {
    torch::Tensor flow, hidden, context;  // [B', 2 | Hd | Cd, h, w] at the current scale
    int64_t H = 0, W = 0;                 // the input's size
    bool low = false;                     // the network's precision (bfloat16)
    RGMOutput* record = nullptr;          // where every prediction goes (training), or none
  };
  using Correlate = std::function<torch::Tensor(const torch::Tensor& coords)>;
  // One scale of the cascade: `iterations` updates of `block`, each on the
  // correlation `correlate(coords)` at the current flow (detached before
  // every update, as RAFT). Each prediction at full resolution (bilinear, or
  // convex upsampling at 1/2 with the step's mask) is recorded when asked; the
  // last one is returned at 1/2, where matching needs it. `profile` (three
  // section names: correlation, update, upsampling) times the parts of each
  // update at 1/2, where most of the time goes.
  torch::Tensor RefineScale(Cascade* c, UpdateBlock& block, int iterations, int scale, const Correlate& correlate,
                            const std::array<const char*, 3>* profile);
  // 1/8: the all-pairs correlation pyramid (a volume, or on the fly when
  // large), the initial hidden state and context, global matching (or zero
  // flow), then `iterations` updates.
  Cascade Coarse(const torch::Tensor& ref8, const torch::Tensor& tgt8, int iterations, int64_t H, int64_t W, bool low,
                 RGMOutput* record, std::optional<ProfileScope>* section);
  // 1/4, then 1/2: local correlation, the hidden state upsampled from the
  // scale before; at 1/2 convex upsampling to full resolution, returned.
  torch::Tensor Fine(Cascade* c, const std::array<torch::Tensor, 2>& ref, const std::array<torch::Tensor, 2>& tgt,
                     const std::array<int, 3>& iters, std::optional<ProfileScope>* section);
  torch::Tensor mean_, std_;
  FeaturePyramid pyramid_{nullptr};
  FeatureTransformer transformer8_{nullptr}, transformer4_{nullptr};
  torch::nn::Conv2d fuse84_{nullptr};
  torch::nn::Conv2d hidden_init_{nullptr};
  torch::nn::Conv2d context8_{nullptr}, context4_{nullptr}, context2_{nullptr};
  torch::nn::Conv2d hidden84_{nullptr}, hidden42_{nullptr};
  UpdateBlock update8_{nullptr}, update4_{nullptr}, update2_{nullptr};
};
TORCH_MODULE(RGM);

}  // namespace rgm
