// The dense-match API the pipeline calls: two images of any size and layout
// in, flows A->B and B->A at the original resolutions with certainties out.
//
// Pixel convention of DenseMatch: pixel (i, j) has its centre at (x, y) =
// (j, i); flow(p) = q - p with q in the other image's pixels. COLMAP
// coordinates are these + 0.5 (util/correspondence.h).
#pragma once

#include <torch/torch.h>

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "network/options.h"
#include "network/weights.h"
#include "network/precision.h"
#include "util/lru_cache.h"
#include "util/options.h"

namespace rgm {

// One direction of a dense match, queried at points of its reference image
// (original pixels, the convention above): either full-resolution maps, or
// the network's working-resolution maps mapped to original pixels on the fly
// -- what anchored keypoints need (a few thousand look-ups a pair instead of
// 1.5 M pixels a direction). Both give the same values as FlowToOriginal.
class FlowField {
 public:
  FlowField() = default;
  // Maps at the reference image's original resolution.
  FlowField(cv::Mat flow, cv::Mat certainty);
  // Maps at the working resolution (working pixels; the padded canvas may be
  // larger than `work_ref`), of an image of `size_ref` resized to `work_ref`,
  // towards one of `size_tgt` resized to `work_tgt`.
  FlowField(cv::Mat work_flow, cv::Mat work_certainty, cv::Size size_ref, cv::Size work_ref, cv::Size size_tgt,
            cv::Size work_tgt);
  // A field made on an aligned canvas (matcher/alignment.h), composed: p ->
  // c = inner_from_ref(p) -> c + inner(c) -> tgt_from_inner(.) - p; certainty
  // 0 where p lands off the canvas. `size_ref`: the reference image's size.
  FlowField(std::shared_ptr<const FlowField> inner, const cv::Matx33d& inner_from_ref,
            const cv::Matx33d& tgt_from_inner, cv::Size size_ref);
  bool empty() const { return flow_.empty(); }
  cv::Size size() const { return size_ref_; }  // of the reference image, original pixels
  // Flow q - p at p = (x, y), bilinear.
  cv::Vec2f Flow(float x, float y) const;
  // Certainty at the pixel nearest to (x, y).
  float Certainty(float x, float y) const;
  // The flow's local affine map at p: J = I + d flow / d p by central
  // differences between the pixels nearest to p -+ step (clipped at the borders).
  cv::Matx22f Jacobian(float x, float y, float step) const;

 private:
  cv::Mat flow_, certainty_;
  bool working_ = false;
  cv::Size size_ref_;
  double sx_ref_ = 1, sy_ref_ = 1, sx_tgt_ = 1, sy_tgt_ = 1;  // working / original
  cv::Size work_ref_;
  std::shared_ptr<const FlowField> inner_;  // composed through homographies when set
  cv::Matx33d inner_from_ref_, tgt_from_inner_;
};

struct DenseMatch {
  // Full-resolution maps (empty when the matcher made only the working ones,
  // DenseMatcherOptions::full_resolution; MakeFullResolution() fills them).
  cv::Mat flow_ab;       // CV_32FC2, size of A
  cv::Mat certainty_ab;  // CV_32F in [0, 1], size of A
  cv::Mat flow_ba;       // CV_32FC2, size of B
  cv::Mat certainty_ba;  // CV_32F, size of B
  double scale_a = 1.0;  // working / original resolution of A and B
  double scale_b = 1.0;
  // The network's working-resolution maps (working pixels, padded canvas),
  // when it made no full-resolution ones; with the sizes that map them back.
  cv::Mat work_flow_ab, work_certainty_ab, work_flow_ba, work_certainty_ba;
  cv::Size size_a, size_b, work_a, work_b;
  // A match made on an aligned canvas (matcher/alignment.h): the canvas
  // pair's own match and where A's and B's pixels land on the canvas;
  // ab()/ba() compose through them, so callers see original pixels.
  std::shared_ptr<const DenseMatch> canvas;
  cv::Matx33d canvas_from_a = cv::Matx33d::eye(), canvas_from_b = cv::Matx33d::eye();

  FlowField ab() const;  // A -> B at A's pixels, whichever maps are there
  FlowField ba() const;
  // Fills the full-resolution maps from the working ones (no-op when present).
  void MakeFullResolution();
};

// An image handed to a matcher: its name in the database and its pixels as
// read by ReadImage (8/16-bit, 1/3/4 channels).
struct ImageView {
  std::string name;
  cv::Mat pixels;
};

// What the pipeline needs from a dense matcher (the network, or exact
// correspondences from a renderer in tests). Every member is pure, so that a
// wrapper (StoredDenseMatcher) cannot compile without passing each one on.
class DenseMatcherInterface {
 public:
  virtual ~DenseMatcherInterface() = default;
  virtual DenseMatch Match(const ImageView& a, const ImageView& b) = 0;
  // For people: the log line (may name paths, threads, the device).
  virtual std::string Describe() const = 0;
  // What changes the matches it makes, and nothing else: the key of match
  // caches, shard files and the check of keypoints written by an earlier
  // run. The model's checksum (not its path), working size, iterations,
  // certainty and its threshold, precision; never threads, paths, devices
  // or cache sizes, so that it is the same on every machine of a cluster.
  virtual std::string Fingerprint() const = 0;
  // Whether Match must fill the full-resolution maps (true) or may return
  // only what DenseMatch::ab()/ba() need (false: cheaper for look-ups at
  // points). Matchers without a cheaper form ignore it.
  virtual void SetFullResolution(bool full) = 0;
  // Local features of one image for retrieval (sfm/retrieval.h): one CV_32F
  // row per location. Matchers without features raise a user error
  // (NoLocalFeatures).
  virtual cv::Mat LocalFeatures(const ImageView& image) = 0;
  // Whether LocalFeatures gives features (--match_type auto falls back to
  // every pair without them).
  virtual bool HasLocalFeatures() const = 0;
  // The certainty from which a match counts as certain: 0.5 for the
  // forward-backward check; for a trained head, the threshold calibrated on
  // held-out pairs and stored in the model file ("certainty.threshold").
  // What --Anchors.min_certainty and --Sampling.min_certainty default to.
  virtual double CertaintyThreshold() const = 0;
  // The longer side at which the matcher looks at an image (0: any): the
  // size an aligned canvas is rendered at (matcher/alignment.h).
  virtual int WorkingMaxSide() const = 0;
  // Whether Match takes any pixels (false: only images it knows by name, as
  // the renderer's exact matcher in tests): aligned canvases need it.
  virtual bool MatchesAnyImage() const = 0;
  // The arithmetic the network runs in: "float32", "bfloat16" or "mixed"
  // (bfloat16 but the refinement) ("" for a matcher without the choice).
  virtual std::string PrecisionName() const = 0;
  // Runs in `precision` from now on where the precision was left to the
  // machine (--Matcher.precision auto): a workspace keeps the first run's
  // choice, so that shards on CPUs with and without bfloat16 and reruns on
  // another machine match alike. False (nothing changed) where the user
  // chose one, or the matcher cannot.
  virtual bool AdoptPrecision(const std::string& precision) = 0;
};

// LocalFeatures of a matcher that has none: a user error naming the image.
[[noreturn]] void NoLocalFeatures(const DenseMatcherInterface& matcher, const ImageView& image);

// Where a match's certainty comes from (--Matcher.certainty).
enum class CertaintySource {
  kAuto,             // the head once trained, else the forward-backward check
  kHead,             // the uncertainty head
  kForwardBackward,  // the forward-backward check ("fb")
  kBoth,             // the head times the forward-backward mask
};
const ChoiceTable<CertaintySource>& CertaintySourceChoices();

struct DenseMatcherOptions {
  std::string weights_path;          // an RGM weights file
  int max_image_size = 576;          // longer side at the working resolution (BENCHMARKS.md: as accurate as 640, 1.5x faster)
  std::string iterations;            // "12,12,2"; empty: the model's eval iterations (see below)
  // The caller refines every match at full resolution (anchored keypoints):
  // without `iterations`, the model's iterations but none at 1/2, whose
  // precision the full-resolution refinement replaces (BENCHMARKS.md: as
  // accurate on the development scenes, 15 % less network).
  bool refined_at_full_resolution = false;
  CertaintySource certainty = CertaintySource::kAuto;
  double fb_alpha1 = 0.05;           // forward-backward check (working pixels)
  double fb_alpha2 = 0.5;
  int threads = 0;                   // 0: all cores
  int max_corr_mb = 256;             // larger 1/8 correlation volumes are replaced by on-the-fly lookups
  bool use_cuda = true;              // when LibTorch has CUDA
  Precision precision = Precision::kAuto;  // CPU only

  // From this many padded working megapixels per pair on, buffers of 4 MiB
  // and more are returned to the system as soon as they are freed (glibc's
  // mmap threshold): at 1024x768 the heap otherwise keeps ~700 MB of freed
  // attention scores resident. It costs speed, so small images keep the
  // default allocator. 0: never.
  double low_memory_mpx = 0.5;
  // Fill DenseMatch's full-resolution maps (false: only the working ones,
  // for callers that look the flow up at points).
  bool full_resolution = true;
  // Feature pyramids kept per image (by name) across its pairs, up to this
  // many MiB (least recently used dropped first); 0: none kept.
  int feature_cache_mb = 512;
  // Overlap check: a pair stops after the 1/8 scale (no matches) when fewer
  // than this fraction of its 1/8 pixels pass the forward-backward check in
  // both directions. 0: off. At 0.05 (BENCHMARKS.md) it stopped
  // 15 of fountain-P11's 55 pairs and 45 of Herz-Jesus-P25's 300 with the
  // databases' and models' AUC as without it (the thinned scenes the same or
  // higher); a stopped pair can still be matched through third images and by
  // the alignment.
  double min_overlap = 0.05;

  // Each bad value a UserError naming its --Matcher.* flag; commands call it
  // after parsing, the matcher's constructor again.
  void Check() const;
};

class RGMDenseMatcher : public DenseMatcherInterface {
 public:
  explicit RGMDenseMatcher(const DenseMatcherOptions& options);
  DenseMatch Match(const ImageView& a, const ImageView& b) override;
  DenseMatch Match(const cv::Mat& image_a, const cv::Mat& image_b) { return Match({"", image_a}, {"", image_b}); }
  // Several pairs: those of the same padded working size go through the
  // network as one batch (both directions of each). Results in input order,
  // identical to matching each pair alone.
  std::vector<DenseMatch> MatchBatch(const std::vector<std::pair<ImageView, ImageView>>& pairs);
  std::string Describe() const override;
  std::string Fingerprint() const override;
  double CertaintyThreshold() const override { return certainty_threshold_; }
  int WorkingMaxSide() const override { return options_.max_image_size; }
  bool MatchesAnyImage() const override { return true; }
  void SetFullResolution(bool full) override { options_.full_resolution = full; }
  std::string PrecisionName() const override;
  bool AdoptPrecision(const std::string& precision) override;
  // The image's 1/8-scale pyramid features (the network's coarsest, before
  // attention), one row per location; the pyramid is kept in the feature
  // cache for the image's pairs.
  cv::Mat LocalFeatures(const ImageView& image) override;
  bool HasLocalFeatures() const override { return true; }
  // Feature pyramids reused from the per-image cache so far.
  int64_t feature_cache_hits() const { return feature_cache_.hits(); }
  const MatcherNet& net() const { return net_; }
  const std::array<int, 3>& iterations() const { return iters_; }

 private:
  // A pair as the network sees it: RGB, its working sizes, the padded canvas.
  struct PreparedPair {
    cv::Size size_a, size_b, work_a, work_b, padded;
  };
  // The kept feature pyramids of a group of pairs of one padded size, [a x n,
  // b x n] (null where not kept), and their cache keys.
  std::vector<std::shared_ptr<const FeaturePyramidOutput>> KeptFeatures(
      const std::vector<std::pair<ImageView, ImageView>>& pairs, const std::vector<PreparedPair>& prep,
      const std::vector<size_t>& group, std::vector<std::string>* keys);
  // The group's feature pyramids, [a x n, b x n]: those not in `kept`
  // computed in one batch from the canvases `ta`, `tb` (made for those
  // images at least) and kept per image across its pairs.
  FeaturePyramidOutput GroupFeatures(std::vector<std::shared_ptr<const FeaturePyramidOutput>> kept,
                                     const std::vector<std::string>& keys, const torch::Tensor& ta,
                                     const torch::Tensor& tb);
  // The certainty of the group's flows [a->b x n, b->a x n] (the head, the
  // forward-backward check or their product), zero outside either image's
  // real area: [2n, Hp, Wp] on the CPU.
  torch::Tensor GroupCertainty(const RGMOutput& out, const std::vector<PreparedPair>& prep,
                               const std::vector<size_t>& group);
  // Runs in `precision` (not auto) from now on.
  void UsePrecision(Precision precision);
  // The feature cache's key of an image ("" when it is not cached).
  std::string FeatureKey(const ImageView& view, const cv::Size& work, const cv::Size& padded) const;
  // Computed features, kept in the cache under `key` (not kept when it is "").
  std::shared_ptr<const FeaturePyramidOutput> KeepFeatures(const std::string& key, FeaturePyramidOutput features);

  DenseMatcherOptions options_;
  LruCache<std::string, FeaturePyramidOutput> feature_cache_;
  MatcherNet net_{nullptr};
  std::array<int, 3> iters_;
  // The certainty in use, resolved once from --Matcher.certainty ("auto":
  // the head once trained, else the forward-backward mask; "both": their product).
  double certainty_threshold_ = 0.5;
  bool use_head_ = false;
  bool use_fb_ = true;
  torch::Device device_ = torch::kCPU;
  Precision precision_ = Precision::kFloat32;  // resolved (never auto); UsePrecision sets the network's
  std::string model_checksum_;  // of the weights file's bytes
  std::string model_label_;     // "uncertainty step 10000"
  std::string certainty_name_;  // the certainty in use ("head", "fb", "both")
};

// The working size of an image (aspect kept, longer side max_size) and the
// padded canvas both images share (multiples of `multiple`).
cv::Size WorkingSize(const cv::Size& original, int max_size);
cv::Size PaddedSize(const cv::Size& a, const cv::Size& b, int multiple);

// Maps a working-resolution flow [2, Hp, Wp] (and certainty [Hp, Wp]) of an
// image of original size `size_a` resized to `work_a`, towards an image of
// original size `size_b` resized to `work_b`, back to original pixels:
// p_w = (p + 0.5) s_a - 0.5, q = (p_w + f(p_w) + 0.5) / s_b - 0.5, flow = q - p.
void FlowToOriginal(const torch::Tensor& flow_work, const torch::Tensor& certainty_work, const cv::Size& size_a,
                    const cv::Size& work_a, const cv::Size& size_b, const cv::Size& work_b, cv::Mat* flow,
                    cv::Mat* certainty);

}  // namespace rgm
