#include "train/sources.h"

#include <sstream>

#include "synth/homography_pairs.h"
#include "synth/photo_bank.h"
#include "util/logging.h"

namespace rgm {
namespace {

class HomographySource : public FlowSource {
 public:
  HomographySource(std::shared_ptr<PhotoBank> bank, const HomographyPairOptions& o, bool augment)
      : bank_(std::move(bank)), generator_(bank_.get(), o), augment_(augment) {}
  FlowSample Sample(std::mt19937& rng) override {
    FlowSample s = generator_.Sample(rng);
    if (augment_) PhotometricAugment(s, rng);
    return s;
  }
  std::string Name() const override { return "homography(" + std::to_string(bank_->size()) + " photos)"; }

 private:
  std::shared_ptr<PhotoBank> bank_;
  HomographyPairGenerator generator_;
  bool augment_;
};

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

  HomographyPairOptions hp;
  hp.height = o.height;
  hp.width = o.width;
  TrainingData data;
  data.train = std::make_shared<MixedSource>();
  MixedSource validation;
  for (const auto& [name, weight] : ParseDataList(o.data)) {
    if (name == "homography") {
      data.train->Add(std::make_shared<HomographySource>(train_bank, hp, true), weight);
      validation.Add(std::make_shared<HomographySource>(val_bank, hp, false), weight);
    } else {
      RGM_USER_ERROR << "--data: unknown source '" << name << "' (homography)";
    }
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
