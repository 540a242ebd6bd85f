#include "synth/photo_bank.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <opencv2/imgproc.hpp>

#include "util/image_io.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {

std::vector<std::string> DefaultPhotoFolders() {
  return {"/usr/share/backgrounds", "/usr/share/wallpapers", "/usr/share/skimage/data",
          "/usr/lib/python3/dist-packages/skimage/data"};
}

PhotoBank::PhotoBank(const std::vector<std::string>& folders, const PhotoBankOptions& options) {
  // Group by folder for the "several sizes of one picture" rule.
  std::map<std::string, std::vector<fs::path>> by_folder;
  for (const std::string& folder : folders) {
    std::error_code ec;
    if (!fs::is_directory(folder, ec)) continue;
    for (auto it = fs::recursive_directory_iterator(folder, ec); it != fs::recursive_directory_iterator();
         it.increment(ec)) {
      if (ec) break;
      if (!it->is_regular_file() || !HasImageExtension(it->path().string())) continue;
      const std::string name = it->path().filename().string();
      bool skip = false;
      for (const auto& ex : options.exclude) skip |= name.find(ex) != std::string::npos;
      if (!skip) by_folder[it->path().parent_path().string()].push_back(it->path());
    }
  }
  for (auto& [folder, paths] : by_folder) {
    const bool one_picture = fs::path(folder).filename() == "images" &&
                             fs::path(folder).parent_path().filename() == "contents";
    // In name order: the directory's own order differs between machines,
    // and the validation split (every 8th photo) follows this order.
    std::vector<fs::path> chosen = paths;
    std::sort(chosen.begin(), chosen.end());
    if (one_picture) {
      std::sort(chosen.begin(), chosen.end(), [](const fs::path& a, const fs::path& b) {
        return fs::file_size(a) > fs::file_size(b);
      });
      chosen.resize(1);
    }
    for (const fs::path& p : chosen) {
      cv::Mat image;
      try {
        image = ToRgb8(ReadImage(p.string()));
      } catch (const std::exception& e) {
        LOG_WARN << "photo bank: skipping " << p.string() << ": " << e.what();
        continue;
      }
      if (std::min(image.cols, image.rows) < options.min_side) continue;
      const double scale = static_cast<double>(options.max_side) / std::max(image.cols, image.rows);
      if (scale < 1.0) cv::resize(image, image, cv::Size(), scale, scale, cv::INTER_AREA);
      photos_.push_back(image);
      names_.push_back(p.string());
    }
  }
  if (photos_.empty()) {
    RGM_USER_ERROR << "no training photos found (run scripts/install_training_data.sh)";
  }
}

PhotoBank::PhotoBank(std::vector<cv::Mat> photos) : photos_(std::move(photos)) {
  RGM_CHECK(!photos_.empty()) << "empty photo bank";
  for (size_t i = 0; i < photos_.size(); ++i) names_.push_back("photo" + std::to_string(i));
}

const cv::Mat& PhotoBank::Random(std::mt19937& rng) const {
  std::uniform_int_distribution<size_t> pick(0, photos_.size() - 1);
  return photos_[pick(rng)];
}

}  // namespace rgm
