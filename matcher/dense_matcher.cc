#include "matcher/dense_matcher.h"

#include <malloc.h>

#include <filesystem>
#include <optional>

#include <opencv2/imgproc.hpp>
#include <sstream>

#include "network/geometry.h"
#include "network/precision.h"
#include "matcher/refinement.h"
#include "util/hash.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/profile.h"
#include "util/threads.h"

namespace rgm {

const ChoiceTable<CertaintySource>& CertaintySourceChoices() {
  static const ChoiceTable<CertaintySource> table = {{"auto", CertaintySource::kAuto},
                                                     {"head", CertaintySource::kHead},
                                                     {"fb", CertaintySource::kForwardBackward},
                                                     {"both", CertaintySource::kBoth}};
  return table;
}
namespace {

// glibc keeps freed blocks below its (adaptive, up to 32 MiB) mmap threshold
// in the heap; fixing the threshold at 4 MiB hands large tensors back at once.
void UseLowMemoryAllocation() {
  static const bool done = mallopt(M_MMAP_THRESHOLD, 4 << 20);
  (void)done;
}

torch::Tensor ToTensor(const cv::Mat& rgb8) {
  cv::Mat c = rgb8.isContinuous() ? rgb8 : rgb8.clone();
  auto t = torch::from_blob(c.data, {c.rows, c.cols, 3}, torch::kUInt8).clone();
  return t.permute({2, 0, 1}).to(torch::kFloat32).div_(255.0);  // [3, H, W]
}

// Resized image on a zero canvas: [3, Hp, Wp].
torch::Tensor Canvas(const cv::Mat& rgb8, const cv::Size& work, const cv::Size& padded) {
  cv::Mat resized;
  cv::resize(rgb8, resized, work, 0, 0, work.area() < rgb8.size().area() ? cv::INTER_AREA : cv::INTER_LINEAR);
  auto canvas = torch::zeros({3, padded.height, padded.width});
  canvas.slice(1, 0, work.height).slice(2, 0, work.width).copy_(ToTensor(resized));
  return canvas;
}

cv::Mat TensorToMat(const torch::Tensor& t, int type) {
  auto c = t.contiguous().to(torch::kCPU);
  cv::Mat m(static_cast<int>(c.size(0)), static_cast<int>(c.size(1)), type);
  std::memcpy(m.data, c.data_ptr(), c.numel() * sizeof(float));
  return m;
}

}  // namespace

cv::Size WorkingSize(const cv::Size& original, int max_size) {
  const double s = static_cast<double>(max_size) / std::max(original.width, original.height);
  return {std::max(1, static_cast<int>(std::lround(original.width * s))),
          std::max(1, static_cast<int>(std::lround(original.height * s)))};
}

cv::Size PaddedSize(const cv::Size& a, const cv::Size& b, int multiple) {
  auto up = [multiple](int v) { return (v + multiple - 1) / multiple * multiple; };
  return {up(std::max(a.width, b.width)), up(std::max(a.height, b.height))};
}

void FlowToOriginal(const torch::Tensor& flow_work, const torch::Tensor& certainty_work, const cv::Size& size_a,
                    const cv::Size& work_a, const cv::Size& size_b, const cv::Size& work_b, cv::Mat* flow,
                    cv::Mat* certainty) {
  const double sax = static_cast<double>(work_a.width) / size_a.width;
  const double say = static_cast<double>(work_a.height) / size_a.height;
  const double sbx = static_cast<double>(work_b.width) / size_b.width;
  const double sby = static_cast<double>(work_b.height) / size_b.height;
  auto opts = flow_work.options();
  auto grid = CoordsGrid(1, size_a.height, size_a.width, opts.dtype(torch::kFloat64));  // [1, 2, H, W] original
  auto px = grid.select(1, 0), py = grid.select(1, 1);
  auto wx = ((px + 0.5) * sax - 0.5).clamp(0, work_a.width - 1);
  auto wy = ((py + 0.5) * say - 0.5).clamp(0, work_a.height - 1);
  auto work_coords = torch::stack({wx, wy}, 1).to(torch::kFloat32);                 // [1, 2, H, W]
  auto fields = torch::cat({flow_work, certainty_work.unsqueeze(0)}, 0).unsqueeze(0);  // [1, 3, Hp, Wp]
  auto sampled = BilinearSample(fields.to(torch::kFloat32), work_coords).squeeze(0).to(torch::kFloat64);
  auto qx = (wx.squeeze(0) + sampled[0] + 0.5) / sbx - 0.5;
  auto qy = (wy.squeeze(0) + sampled[1] + 0.5) / sby - 0.5;
  auto f = torch::stack({qx - px.squeeze(0), qy - py.squeeze(0)}, -1).to(torch::kFloat32);  // [H, W, 2]
  *flow = TensorToMat(f.view({size_a.height, size_a.width * 2}), CV_32F).reshape(2, size_a.height);
  *certainty = TensorToMat(sampled[2].to(torch::kFloat32), CV_32F);
}

namespace {
int64_t FeatureBytes(const FeaturePyramidOutput& f) {
  return static_cast<int64_t>(f.f8.nbytes() + f.f4.nbytes() + f.f2.nbytes() +
                              (f.first8.defined() ? f.first8.nbytes() : 0));
}
}  // namespace

void DenseMatcherOptions::Check() const {
  std::error_code ec;
  if (!weights_path.empty() && std::filesystem::is_directory(weights_path, ec)) {
    RGM_USER_ERROR << "--Matcher.weights_path " << weights_path << ": is a folder, not a weights file";
  }
  CheckOption(max_image_size >= 64, "Matcher.max_image_size", max_image_size, "must be at least 64");
  if (!iterations.empty()) ParseIterations(iterations, "Matcher.iterations");
  CheckOption(threads >= 0, "Matcher.threads", threads, "must not be negative (0: all cores)");
  CheckOption(max_corr_mb > 0, "Matcher.max_corr_mb", max_corr_mb, "must be positive");
  CheckOption(low_memory_mpx >= 0, "Matcher.low_memory_mpx", low_memory_mpx, "must not be negative");
  CheckOption(feature_cache_mb >= 0, "Matcher.feature_cache_mb", feature_cache_mb, "must not be negative");
  CheckOption(min_overlap >= 0 && min_overlap < 1, "Matcher.min_overlap", min_overlap, "must be in [0, 1)");
}

RGMDenseMatcher::RGMDenseMatcher(const DenseMatcherOptions& options)
    : options_(options), feature_cache_(static_cast<int64_t>(std::max(options.feature_cache_mb, 0)) << 20, FeatureBytes) {
  options_.Check();
  if (options_.weights_path.empty()) {
    RGM_USER_ERROR << "no matcher weights given (--Matcher.weights_path); the shipped model is models/rgm_small.rgmw";
  }
  SetThreads(options_.threads);
  std::map<std::string, std::string> meta;
  net_ = LoadMatcherNet(options_.weights_path, &meta);
  net_->eval();
  net_->matcher->set_max_corr_bytes(static_cast<int64_t>(options_.max_corr_mb) << 20);
  if (options_.use_cuda && torch::cuda::is_available()) device_ = torch::kCUDA;
  net_->to(device_);
  iters_ = net_->options().eval_iters;
  if (!options_.iterations.empty()) iters_ = ParseIterations(options_.iterations, "Matcher.iterations");
  else if (options_.refined_at_full_resolution) iters_[2] = 0;
  const bool head_trained = meta.count("train.stage") && meta.at("train.stage") == "uncertainty";
  CertaintySource certainty = options_.certainty;
  if (certainty == CertaintySource::kAuto) {
    certainty = head_trained ? CertaintySource::kHead : CertaintySource::kForwardBackward;
  }
  use_head_ = certainty != CertaintySource::kForwardBackward;
  use_fb_ = certainty != CertaintySource::kHead;
  if (use_head_ && !head_trained) {
    LOG_WARN << options_.weights_path << ": the uncertainty head of this model was never trained";
  }
  // The head's calibrated threshold (the forward-backward check's is 0.5).
  if (certainty == CertaintySource::kHead && meta.count("certainty.threshold")) {
    certainty_threshold_ = std::stod(meta.at("certainty.threshold"));
  }
  UsePrecision(ResolvePrecision(options_.precision, device_.is_cuda()));
  net_->matcher->set_min_overlap(options_.min_overlap);
  model_checksum_ = meta["file.content_hash"];
  certainty_name_ = ChoiceName(CertaintySourceChoices(), certainty);
  if (meta.count("train.step")) model_label_ = meta["train.stage"] + " step " + meta["train.step"];
}

void NoLocalFeatures(const DenseMatcherInterface& matcher, const ImageView& image) {
  RGM_USER_ERROR << matcher.Describe() << " gives no features for retrieval pairing (" << image.name
                 << "); use another --match_type";
}

// The log line's format is also read back from match caches written before
// Fingerprint() existed (LegacyResultPart, pipeline/match_cache.h): keep
// "RGM <preset> (<path>[, <label>]), ..., CPU <n> threads" as it is.
std::string RGMDenseMatcher::Describe() const {
  std::ostringstream d;
  d << "RGM " << net_->options().preset << " (" << options_.weights_path;
  if (!model_label_.empty()) d << ", " << model_label_;
  d << "), " << options_.max_image_size << " px, iterations " << iters_[0] << "," << iters_[1] << "," << iters_[2]
    << ", certainty " << certainty_name_ << " (certain from " << certainty_threshold_ << ")"
    << (precision_ != Precision::kFloat32 ? ", " + PrecisionName() : std::string())
    << (options_.min_overlap > 0 ? ", overlap check " + std::to_string(options_.min_overlap) : std::string()) << ", "
    << (device_.is_cuda() ? "CUDA" : "CPU " + std::to_string(torch::get_num_threads()) + " threads");
  return d.str();
}

std::string RGMDenseMatcher::Fingerprint() const {
  std::ostringstream f;
  f << "rgm1 " << net_->options().preset << " model=" << model_checksum_ << " px=" << options_.max_image_size
    << " it=" << iters_[0] << "," << iters_[1] << "," << iters_[2] << " certainty=" << certainty_name_ << "@"
    << certainty_threshold_ << " fb=" << options_.fb_alpha1 << "/" << options_.fb_alpha2
    << " overlap=" << options_.min_overlap << " " << PrecisionName();
  if (precision_ != Precision::kFloat32) f << " volume=bfloat16";  // the 1/8 all-pairs volume is in bfloat16 too
  return f.str();
}

bool RGMDenseMatcher::AdoptPrecision(const std::string& precision) {
  if (precision == PrecisionName()) return true;
  if (options_.precision != Precision::kAuto || device_.is_cuda()) return false;
  for (const auto& [name, p] : PrecisionChoices()) {
    if (name == precision && p != Precision::kAuto) {
      UsePrecision(p);
      return true;
    }
  }
  return false;
}

std::string RGMDenseMatcher::PrecisionName() const { return ChoiceName(PrecisionChoices(), precision_); }

void RGMDenseMatcher::UsePrecision(Precision precision) {
  precision_ = precision;
  net_->matcher->set_bfloat16(precision != Precision::kFloat32);
  net_->matcher->set_float32_refinement(precision == Precision::kMixed);
}

std::shared_ptr<const FeaturePyramidOutput> RGMDenseMatcher::KeepFeatures(const std::string& key,
                                                                         FeaturePyramidOutput features) {
  if (key.empty()) return std::make_shared<const FeaturePyramidOutput>(std::move(features));
  return feature_cache_.Put(key, std::move(features));
}

cv::Mat RGMDenseMatcher::LocalFeatures(const ImageView& view) {
  torch::NoGradGuard no_grad;
  const cv::Mat rgb = ToRgb8(view.pixels);
  const cv::Size work = WorkingSize(rgb.size(), options_.max_image_size);
  const cv::Size padded = PaddedSize(work, work, net_->options().SizeMultiple());
  const std::string key = FeatureKey(view, work, padded);
  std::shared_ptr<const FeaturePyramidOutput> feats = key.empty() ? nullptr : feature_cache_.Find(key);
  if (!feats) {
    FeaturePyramidOutput computed = net_->matcher->Features(Canvas(rgb, work, padded).unsqueeze(0).to(device_));
    feats = KeepFeatures(key, std::move(computed));
  }
  // The locations inside the image (not the padding), [h * w, D].
  const int64_t h = std::max<int64_t>(1, work.height / 8), w = std::max<int64_t>(1, work.width / 8);
  auto f = feats->f8[0].slice(1, 0, h).slice(2, 0, w).to(torch::kCPU, torch::kFloat32);
  f = f.flatten(1).t().contiguous();
  cv::Mat out(static_cast<int>(f.size(0)), static_cast<int>(f.size(1)), CV_32F);
  std::memcpy(out.data, f.data_ptr<float>(), f.numel() * sizeof(float));
  return out;
}

std::string RGMDenseMatcher::FeatureKey(const ImageView& view, const cv::Size& work, const cv::Size& padded) const {
  if (view.name.empty() || options_.feature_cache_mb <= 0) return "";
  // The name, and a sample of the pixels (64 bytes of each of 64 rows): a
  // caller handing different pixels under one name gets no stale features.
  const cv::Mat& px = view.pixels;
  uint64_t h = Fnv1a(kFnvOffset, &px.rows, sizeof(px.rows));
  h = Fnv1a(h, &px.cols, sizeof(px.cols));
  const int type = px.type();
  h = Fnv1a(h, &type, sizeof(type));
  const size_t row_bytes = px.cols * px.elemSize();
  for (int k = 0; k < 64 && px.rows > 0 && row_bytes > 0; ++k) {
    const uchar* row = px.ptr(static_cast<int>(static_cast<int64_t>(k) * px.rows / 64));
    for (size_t b = 0; b < 64; ++b) h = Fnv1a(h, row + b * row_bytes / 64, 1);
  }
  std::ostringstream key;
  key << view.name << '\n' << Hex16(h) << '\n' << work.width << 'x' << work.height << '\n' << padded.width << 'x'
      << padded.height << '\n' << PrecisionName();  // features of the other precision after AdoptPrecision are not these
  return key.str();
}

DenseMatch RGMDenseMatcher::Match(const ImageView& view_a, const ImageView& view_b) {
  return MatchBatch({{view_a, view_b}}).front();
}

std::vector<std::shared_ptr<const FeaturePyramidOutput>> RGMDenseMatcher::KeptFeatures(
    const std::vector<std::pair<ImageView, ImageView>>& pairs, const std::vector<PreparedPair>& prep,
    const std::vector<size_t>& group, std::vector<std::string>* keys) {
  const cv::Size padded = prep[group.front()].padded;
  keys->clear();
  for (size_t k : group) keys->push_back(FeatureKey(pairs[k].first, prep[k].work_a, padded));
  for (size_t k : group) keys->push_back(FeatureKey(pairs[k].second, prep[k].work_b, padded));
  std::vector<std::shared_ptr<const FeaturePyramidOutput>> kept(keys->size());
  for (size_t i = 0; i < keys->size(); ++i) {
    if (!(*keys)[i].empty()) kept[i] = feature_cache_.Find((*keys)[i]);
  }
  return kept;
}

FeaturePyramidOutput RGMDenseMatcher::GroupFeatures(std::vector<std::shared_ptr<const FeaturePyramidOutput>> per_image,
                                                    const std::vector<std::string>& keys, const torch::Tensor& ta,
                                                    const torch::Tensor& tb) {
  std::vector<int64_t> missing;
  for (size_t i = 0; i < per_image.size(); ++i) {
    if (!per_image[i]) missing.push_back(static_cast<int64_t>(i));
  }
  if (!missing.empty()) {
    auto all = torch::cat({ta, tb}, 0);
    auto index = torch::tensor(missing, torch::TensorOptions().dtype(torch::kLong).device(device_));
    const FeaturePyramidOutput computed = net_->matcher->Features(all.index_select(0, index));
    for (size_t m = 0; m < missing.size(); ++m) {
      const int64_t i = missing[m];
      FeaturePyramidOutput one{computed.f8.narrow(0, m, 1).clone(), computed.f4.narrow(0, m, 1).clone(),
                               computed.f2.narrow(0, m, 1).clone(),
                               computed.first8.defined() ? computed.first8.narrow(0, m, 1).clone() : torch::Tensor()};
      per_image[i] = KeepFeatures(keys[i], std::move(one));
    }
  }
  std::vector<torch::Tensor> f8, f4, f2, first8;
  for (const auto& f : per_image) {
    f8.push_back(f->f8), f4.push_back(f->f4), f2.push_back(f->f2);
    if (f->first8.defined()) first8.push_back(f->first8);
  }
  return {torch::cat(f8, 0), torch::cat(f4, 0), torch::cat(f2, 0),
          first8.size() == per_image.size() ? torch::cat(first8, 0) : torch::Tensor()};
}

torch::Tensor RGMDenseMatcher::GroupCertainty(const RGMOutput& out, const std::vector<PreparedPair>& prep,
                                              const std::vector<size_t>& group) {
  const torch::Tensor& flow = out.flow;
  const int64_t n = static_cast<int64_t>(group.size());
  const cv::Size padded = prep[group.front()].padded;
  torch::Tensor cert;  // [2n, Hp, Wp]
  if (use_head_) {
    cert = torch::sigmoid(net_->uncertainty->forward(out.image_ref, out.image_tgt, out.feat_half_ref,
                                                     out.feat_half_tgt, flow)).squeeze(1);
  }
  // The forward-backward check alone (the shipped model's certainty) on the
  // CPU: the check and the inside masks in one pass a field (the tensor path
  // took 10 ms a pair at 576 x 384).
  const bool one_pass = use_fb_ && !use_head_ && flow.device().is_cpu() && flow.scalar_type() == torch::kFloat32;
  if (use_fb_ && !one_pass) {
    auto ab = flow.slice(0, 0, n), ba = flow.slice(0, n, 2 * n);
    auto fb = torch::cat({ForwardBackwardMask(ab, ba, options_.fb_alpha1, options_.fb_alpha2),
                          ForwardBackwardMask(ba, ab, options_.fb_alpha1, options_.fb_alpha2)}, 0)
                  .to(torch::kFloat32);
    cert = cert.defined() ? cert * fb : fb;
  }
  // Field i (reference `ref`, target `tgt`; its reverse field is `rev`).
  auto mask = [&](const cv::Size& ref, const cv::Size& tgt, int64_t i, int64_t rev) {
    if (one_pass) {
      return ForwardBackwardInsideMask(flow[i], flow[rev], options_.fb_alpha1, options_.fb_alpha2, ref.width,
                                       ref.height, tgt.width, tgt.height);
    }
    auto grid = CoordsGrid(1, padded.height, padded.width, flow.options()).squeeze(0) + flow[i];
    auto x = grid[0], y = grid[1];
    auto target_ok = (x >= -0.5) & (x <= tgt.width - 0.5) & (y >= -0.5) & (y <= tgt.height - 0.5);
    auto ref_ok =
        torch::zeros({padded.height, padded.width}, torch::TensorOptions().dtype(torch::kBool).device(device_));
    ref_ok.slice(0, 0, ref.height).slice(1, 0, ref.width).fill_(true);
    return (target_ok & ref_ok).to(torch::kFloat32);
  };
  std::vector<torch::Tensor> masks(2 * n);
  for (int64_t i = 0; i < n; ++i) {
    const PreparedPair& p = prep[group[i]];
    masks[i] = mask(p.work_a, p.work_b, i, n + i);
    masks[n + i] = mask(p.work_b, p.work_a, n + i, i);
  }
  const torch::Tensor valid = torch::stack(masks, 0);
  cert = (cert.defined() ? cert * valid : valid).to(torch::kCPU);
  if (out.stopped_early) cert.zero_();  // no overlap: no matches
  return cert;
}

std::vector<DenseMatch> RGMDenseMatcher::MatchBatch(const std::vector<std::pair<ImageView, ImageView>>& pairs) {
  torch::NoGradGuard no_grad;
  std::optional<ProfileScope> section;
  section.emplace("./1 prepare images");
  std::vector<PreparedPair> prep;
  for (const auto& [va, vb] : pairs) {
    PreparedPair p;
    p.size_a = va.pixels.size();
    p.size_b = vb.pixels.size();
    p.work_a = WorkingSize(p.size_a, options_.max_image_size);
    p.work_b = WorkingSize(p.size_b, options_.max_image_size);
    p.padded = PaddedSize(p.work_a, p.work_b, net_->options().SizeMultiple());
    prep.push_back(p);
  }
  std::vector<DenseMatch> results(pairs.size());
  std::vector<bool> done(pairs.size(), false);
  for (size_t first = 0; first < prep.size(); ++first) {
    if (done[first]) continue;
    // One forward pass for every pair of this padded size.
    std::vector<size_t> group;
    for (size_t k = first; k < prep.size(); ++k) {
      if (!done[k] && prep[k].padded == prep[first].padded) group.push_back(k), done[k] = true;
    }
    if (options_.low_memory_mpx > 0 && prep[first].padded.area() >= options_.low_memory_mpx * 1e6) {
      UseLowMemoryAllocation();
    }
    const cv::Size padded = prep[first].padded;
    const int64_t n = static_cast<int64_t>(group.size());
    std::vector<std::string> keys;
    auto kept = KeptFeatures(pairs, prep, group, &keys);
    // The canvases: only the network's features and the uncertainty head read
    // them, so an image whose features are kept gets a blank one (no resize).
    std::vector<torch::Tensor> as, bs;
    for (int64_t i = 0; i < n; ++i) {
      const auto& [va, vb] = pairs[group[i]];
      const PreparedPair& p = prep[group[i]];
      const auto canvas = [&](const ImageView& v, const cv::Size& work, bool have) {
        return have && !use_head_ ? torch::zeros({3, padded.height, padded.width}) : Canvas(ToRgb8(v.pixels), work, padded);
      };
      as.push_back(canvas(va, p.work_a, kept[i] != nullptr));
      bs.push_back(canvas(vb, p.work_b, kept[n + i] != nullptr));
    }
    auto ta = torch::stack(as, 0).to(device_), tb = torch::stack(bs, 0).to(device_);
    section.emplace("./2 network");
    const FeaturePyramidOutput feats = GroupFeatures(std::move(kept), keys, ta, tb);
    RGMOutput out = net_->matcher->forward(ta, tb, feats, iters_, false, true);  // batch: [a->b x n, b->a x n]
    auto flow = out.flow;                                                 // [2n, 2, Hp, Wp]

    section.emplace("./3 certainty");
    const torch::Tensor cert = GroupCertainty(out, prep, group);  // [2n, Hp, Wp], CPU
    flow = flow.to(torch::kCPU);
    section.emplace("./4 to original resolution");
    for (int64_t i = 0; i < n; ++i) {
      const PreparedPair& p = prep[group[i]];
      DenseMatch& m = results[group[i]];
      m.size_a = p.size_a;
      m.size_b = p.size_b;
      m.work_a = p.work_a;
      m.work_b = p.work_b;
      if (options_.full_resolution) {
        FlowToOriginal(flow[i], cert[i], p.size_a, p.work_a, p.size_b, p.work_b, &m.flow_ab, &m.certainty_ab);
        FlowToOriginal(flow[n + i], cert[n + i], p.size_b, p.work_b, p.size_a, p.work_a, &m.flow_ba,
                       &m.certainty_ba);
      } else {
        const auto hw2 = [](const torch::Tensor& f) {  // [2, H, W] -> CV_32FC2
          auto t = f.permute({1, 2, 0}).contiguous();
          return TensorToMat(t.view({t.size(0), t.size(1) * 2}), CV_32F).reshape(2, static_cast<int>(t.size(0)));
        };
        m.work_flow_ab = hw2(flow[i]);
        m.work_flow_ba = hw2(flow[n + i]);
        m.work_certainty_ab = TensorToMat(cert[i], CV_32F);
        m.work_certainty_ba = TensorToMat(cert[n + i], CV_32F);
      }
      m.scale_a = static_cast<double>(p.work_a.width) / p.size_a.width;
      m.scale_b = static_cast<double>(p.work_b.width) / p.size_b.width;
    }
  }
  return results;
}

}  // namespace rgm
