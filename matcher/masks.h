// Masks as COLMAP reads them (--ImageReader.mask_path DIR): the mask of image
// NAME is DIR/NAME.png, of the image's size; its black (0) pixels are
// ignored: no keypoint and no match end there, in any stage.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "util/correspondence.h"

namespace rgm {

// DIR/NAME.png (NAME with its own extension and sub-folders, as COLMAP).
std::string MaskPath(const std::string& mask_dir, const std::string& image_name);

// DIR/NAME.png, which must exist: UserError naming it otherwise.
std::string RequireMask(const std::string& mask_dir, const std::string& image_name);

// The mask of an image of `size`, one byte per pixel (0: ignored). UserError
// naming the file when it is missing, unreadable, or of another size.
cv::Mat ReadMask(const std::string& mask_dir, const std::string& image_name, const cv::Size& size);

// Whether a COLMAP pixel position (centres at +0.5) falls on a kept pixel; an
// empty mask keeps everything, a position outside the image nothing.
inline bool Unmasked(const cv::Mat& mask, float x, float y) {
  if (mask.empty()) return true;
  const int c = static_cast<int>(std::floor(x)), r = static_cast<int>(std::floor(y));
  return c >= 0 && r >= 0 && c < mask.cols && r < mask.rows && mask.at<uint8_t>(r, c) != 0;
}

// The points on kept pixels, in their order.
template <typename Point>
std::vector<Point> KeepUnmasked(const std::vector<Point>& points, const cv::Mat& mask) {
  if (mask.empty()) return points;
  std::vector<Point> kept;
  for (const Point& p : points) {
    if (Unmasked(mask, p[0], p[1])) kept.push_back(p);
  }
  return kept;
}

// Drops the matches with an end on an ignored pixel of its image; returns how many.
int64_t DropMaskedMatches(std::vector<Correspondence>* matches, const cv::Mat& mask1, const cv::Mat& mask2);

}  // namespace rgm
