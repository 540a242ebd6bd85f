#include "matcher/masks.h"

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {

std::string MaskPath(const std::string& mask_dir, const std::string& image_name) {
  return (fs::path(mask_dir) / (image_name + ".png")).string();
}

std::string RequireMask(const std::string& mask_dir, const std::string& image_name) {
  const std::string path = MaskPath(mask_dir, image_name);
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    RGM_USER_ERROR << path << ": the mask of " << image_name << " does not exist (--ImageReader.mask_path " << mask_dir
                   << " needs DIR/NAME.png for every image)";
  }
  return path;
}

cv::Mat ReadMask(const std::string& mask_dir, const std::string& image_name, const cv::Size& size) {
  const std::string path = RequireMask(mask_dir, image_name);
  cv::Mat mask = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (mask.empty()) RGM_USER_ERROR << path << ": cannot be read as an image (the mask of " << image_name << ")";
  if (mask.cols != size.width || mask.rows != size.height) {
    RGM_USER_ERROR << path << ": the mask is " << mask.cols << "x" << mask.rows << " but " << image_name << " is "
                   << size.width << "x" << size.height;
  }
  if (mask.channels() > 1) {
    std::vector<cv::Mat> channels;
    cv::split(mask, channels);
    mask = channels[0].clone();
    for (size_t c = 1; c < std::min<size_t>(channels.size(), 3); ++c) cv::max(mask, channels[c], mask);
  }
  cv::Mat keep;
  cv::compare(mask, 0, keep, cv::CMP_NE);  // 255 where kept
  return keep;
}

int64_t DropMaskedMatches(std::vector<Correspondence>* matches, const cv::Mat& mask1, const cv::Mat& mask2) {
  if (mask1.empty() && mask2.empty()) return 0;
  const size_t before = matches->size();
  matches->erase(std::remove_if(matches->begin(), matches->end(),
                                [&](const Correspondence& c) {
                                  return !Unmasked(mask1, c.x1, c.y1) || !Unmasked(mask2, c.x2, c.y2);
                                }),
                 matches->end());
  return static_cast<int64_t>(before - matches->size());
}

}  // namespace rgm
