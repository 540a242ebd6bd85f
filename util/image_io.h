// Reading images with clear errors.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace rgm {

// Reads an image as 8-bit or 16-bit, 1, 3 or 4 channels (BGR order, as
// OpenCV). Throws UserError naming the file when it is missing, unreadable or
// truncated (JPEG without its end marker, PNG without IEND).
cv::Mat ReadImage(const std::string& path);

// Converts any image from ReadImage to 8-bit 3-channel RGB.
cv::Mat ToRgb8(const cv::Mat& image);

// Writes an image; throws UserError when the file cannot be written.
void WriteImage(const std::string& path, const cv::Mat& image, int jpeg_quality = 95);

// Reads only the width and height (decoding the image).
cv::Size ReadImageSize(const std::string& path);

// A content fingerprint of a file without reading all of it: its size in
// bytes and an FNV-1a hash of its first and last 64 KiB ("BYTES-HASH"). A
// replaced photograph changes it; a copy or a touched file does not. Throws
// UserError naming the file when it cannot be read.
std::string FileFingerprint(const std::string& path);

// Whether the extension is one of the image types we read.
bool HasImageExtension(const std::string& path);

// Image files under `root`, recursively, as paths relative to root, sorted.
// Throws UserError when root is not a folder or holds no images.
std::vector<std::string> ListImages(const std::string& root);

}  // namespace rgm
