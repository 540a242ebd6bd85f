#include "train/sources.h"

#include <sstream>

#include "synth/homography_pairs.h"
#include "synth/layer_pairs.h"
#include "train/readers.h"
#include "synth/renderer.h"
#include "synth/scene.h"
#include "synth/photo_bank.h"
#include "util/logging.h"

namespace rgm {
namespace {

// Pairs from a generator over photographs (homography pairs, moving layers),
// augmented for training.
template <typename Generator, typename Options>
class GeneratedSource : public FlowSource {
 public:
  GeneratedSource(std::string kind, std::shared_ptr<PhotoBank> bank, const Options& o, bool augment)
      : kind_(std::move(kind)), bank_(std::move(bank)), generator_(bank_.get(), o), augment_(augment) {}
  FlowSample Sample(std::mt19937& rng) override {
    FlowSample s = generator_.Sample(rng);
    if (augment_) PhotometricAugment(s, rng);
    return s;
  }
  std::string Name() const override { return kind_ + "(" + std::to_string(bank_->size()) + " photos)"; }

 private:
  std::string kind_;
  std::shared_ptr<PhotoBank> bank_;
  Generator generator_;
  bool augment_;
};
using HomographySource = GeneratedSource<HomographyPairGenerator, HomographyPairOptions>;
// Independently moving cut-out objects over a background (FlyingChairs-like).
using LayerSource = GeneratedSource<LayerPairGenerator, LayerPairOptions>;

// Rendered 3D scenes (the TartanAir-Sampled recipe on scenes we can render):
// a textured room with boxes and planes, two cameras with large baselines and
// rotations, flow from depth and poses, valid by the forward-backward check.
class SceneSource : public FlowSource {
 public:
  SceneSource(std::shared_ptr<PhotoBank> bank, int height, int width, bool augment)
      : bank_(std::move(bank)), height_(height), width_(width), augment_(augment) {}

  FlowSample Sample(std::mt19937& rng) override {
    for (int attempt = 0;; ++attempt) {
      if (uses_ >= kPairsPerScene || scene_.quads.empty()) {
        scene_ = RandomScene(rng, bank_.get());
        uses_ = 0;
      }
      ++uses_;
      PinholeCamera a, b;
      RandomCameraPair(rng, &a, &b);
      FlowSample reverse;
      FlowSample s = RenderPair(scene_, a, b, &reverse, false);
      if (std::uniform_int_distribution<int>(0, 1)(rng)) std::swap(s, reverse);
      const double valid = cv::countNonZero(s.valid) / static_cast<double>(s.valid.total());
      if (valid < 0.25 && attempt < 8) continue;
      if (augment_) PhotometricAugment(s, rng);
      return s;
    }
  }
  std::string Name() const override { return "scenes(" + std::to_string(bank_->size()) + " photos)"; }

 private:
  static constexpr int kPairsPerScene = 4;

  void RandomCameraPair(std::mt19937& rng, PinholeCamera* a, PinholeCamera* b) const {
    auto u = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
    const double s = 8.0;  // SceneOptions::room_half_size
    const Eigen::Vector3d ca(u(-0.6, 0.6) * s, u(-0.3, 0.3) * s, u(-0.6, 0.6) * s);
    const Eigen::Vector3d target(u(-0.4, 0.4) * s, u(-0.2, 0.3) * s, u(-0.4, 0.4) * s);
    const double focal = u(0.5, 1.1) * width_;
    *a = PinholeCamera::LookAt(ca, target, u(-0.2, 0.2), width_, height_, focal);
    // Baseline relative to the viewing distance: small to wide.
    const double distance = (target - ca).norm();
    Eigen::Vector3d dir(u(-1, 1), u(-0.5, 0.5), u(-1, 1));
    dir.normalize();
    const double baseline = distance * u(0.02, 0.35);
    const Eigen::Vector3d cb = ca + baseline * dir;
    const Eigen::Vector3d target_b = target + Eigen::Vector3d(u(-1, 1), u(-0.5, 0.5), u(-1, 1)) * 0.15 * distance;
    const double roll = u(0, 1) < 0.2 ? u(-0.8, 0.8) : u(-0.25, 0.25);
    *b = PinholeCamera::LookAt(cb, target_b, roll, width_, height_, focal * std::exp(u(-0.25, 0.25)));
  }

  std::shared_ptr<PhotoBank> bank_;
  int height_, width_;
  bool augment_;
  Scene scene_;
  int uses_ = 0;
};

// Wide baselines: scale changes up to 4x either way, any in-plane rotation,
// strong perspective.
HomographyPairOptions WideHomographyOptions(HomographyPairOptions wide) {
  wide.max_rotation_deg = 180;
  wide.large_rotation_prob = 0;
  wide.min_scale = 0.25;
  wide.max_scale = 4.0;
  wide.max_perspective = 0.3;
  wide.mild_prob = 0.1;
  return wide;
}

HomographyPairOptions HomographyOptions(const TrainOptions& o) {
  HomographyPairOptions hp;
  hp.height = o.height;
  hp.width = o.width;
  return hp;
}

LayerPairOptions LayerOptions(const TrainOptions& o) {
  LayerPairOptions lp;
  lp.height = o.height;
  lp.width = o.width;
  return lp;
}

std::vector<std::pair<std::string, double>> ParseDataList(const std::string& text) {
  std::vector<std::pair<std::string, double>> list;
  std::stringstream s(text);
  std::string item;
  while (std::getline(s, item, ',')) {
    const size_t eq = item.find('=');
    const std::string name = item.substr(0, eq);
    double weight = 1.0;
    if (eq != std::string::npos) weight = std::stod(item.substr(eq + 1));
    if (weight <= 0) RGM_USER_ERROR << "--data: weight of '" << name << "' must be positive";
    list.emplace_back(name, weight);
  }
  if (list.empty()) RGM_USER_ERROR << "--data names no training source";
  return list;
}

// Training pairs from every source in `list` over the training photos (one
// lane: the sources keep state, so each data thread has its own).
std::shared_ptr<MixedSource> TrainingSource(const std::vector<std::pair<std::string, double>>& list,
                                            const std::shared_ptr<PhotoBank>& bank, const TrainOptions& o) {
  const HomographyPairOptions hp = HomographyOptions(o);
  auto train = std::make_shared<MixedSource>();
  for (const auto& [name, weight] : list) {
    if (name == "homography") {
      train->Add(std::make_shared<HomographySource>("homography", bank, hp, true), weight);
    } else if (name == "homography_wide") {
      train->Add(std::make_shared<HomographySource>("homography_wide", bank, WideHomographyOptions(hp), true), weight);
    } else if (name == "layers") {
      train->Add(std::make_shared<LayerSource>("layers", bank, LayerOptions(o), true), weight);
    } else if (name == "scenes") {
      train->Add(std::make_shared<SceneSource>(bank, o.height, o.width, true), weight);
    } else if (name.find(':') != std::string::npos) {
      // A real dataset: KIND:PATH (validation stays on the held-out synthetic pairs).
      SpatialAugmentOptions spatial;
      spatial.crop_height = o.height;
      spatial.crop_width = o.width;
      const std::string kind = name.substr(0, name.find(':')), path = name.substr(name.find(':') + 1);
      train->Add(MakeDatasetReader(kind, path, spatial, true), weight);
    } else {
      RGM_USER_ERROR << "--data: unknown source '" << name
                     << "' (homography, homography_wide, layers, scenes, or KIND:PATH with KIND chairs, things, sintel, kitti, tartanair, "
                        "megadepth)";
    }
  }
  return train;
}

}  // namespace

TrainingData MakeTrainingData(const TrainOptions& o) {
  const auto folders = o.photo_folders.empty() ? DefaultPhotoFolders() : o.photo_folders;
  PhotoBank all(folders);
  // Every 8th photo is held out for validation.
  std::vector<cv::Mat> train_photos, val_photos;
  for (size_t i = 0; i < all.size(); ++i) (i % 8 == 3 ? val_photos : train_photos).push_back(all.photo(i));
  if (val_photos.empty()) val_photos.push_back(all.photo(0));
  auto train_bank = std::make_shared<PhotoBank>(train_photos);
  auto val_bank = std::make_shared<PhotoBank>(val_photos);

  const auto list = ParseDataList(o.data);
  TrainingData data;
  for (int lane = 0; lane < o.data_threads; ++lane) data.train.push_back(TrainingSource(list, train_bank, o));

  // Validation: the synthetic sources over the held-out photos, unaugmented.
  const HomographyPairOptions hp = HomographyOptions(o);
  MixedSource validation;
  int validation_sources = 0;
  std::shared_ptr<HomographySource> wide_validation;
  for (const auto& [name, weight] : list) {
    if (name == "homography") {
      validation.Add(std::make_shared<HomographySource>("homography", val_bank, hp, false), weight);
      ++validation_sources;
    } else if (name == "homography_wide") {
      // Training only: the validation set stays that of the other sources
      // (comparable across runs); rgm_bench_wide measures this regime.
      wide_validation = std::make_shared<HomographySource>("homography_wide", val_bank, WideHomographyOptions(hp), false);
    } else if (name == "layers") {
      validation.Add(std::make_shared<LayerSource>("layers", val_bank, LayerOptions(o), false), weight);
      ++validation_sources;
    } else if (name == "scenes") {
      validation.Add(std::make_shared<SceneSource>(val_bank, o.height, o.width, false), weight);
      ++validation_sources;
    }
  }
  // Wide baselines alone (or with real datasets only): validated on their own held-out pairs.
  if (validation_sources == 0 && wide_validation) validation.Add(wide_validation, 1.0), ++validation_sources;
  if (validation_sources == 0 && o.validation_pairs > 0) {
    RGM_USER_ERROR << "--data " << o.data << ": validation needs a synthetic source (homography, homography_wide, "
                                             "layers or scenes) beside the datasets";
  }
  std::mt19937 val_rng(20261212);
  std::vector<FlowSample> samples;
  for (int i = 0; i < o.validation_pairs; ++i) {
    samples.push_back(validation.Sample(val_rng));
    if (samples.size() == 4 || i + 1 == o.validation_pairs) {
      data.validation.push_back(ToBatch(samples));
      samples.clear();
    }
  }
  return data;
}

}  // namespace rgm
