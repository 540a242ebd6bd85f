#include "util/image_io.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>
#ifdef RGM_IMAGE_CODEC_STB
// A training-only build (CMakeLists.txt) on a machine without OpenCV's codecs.
#define STB_IMAGE_IMPLEMENTATION
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <stb_image.h>
#include <stb_image_write.h>
#else
#include <opencv2/imgcodecs.hpp>
#endif

#include "util/hash.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

// Checks the container of JPEG and PNG files for truncation, which OpenCV
// only reports as a warning while returning a partly grey image.
void CheckNotTruncated(const std::string& path, const std::vector<unsigned char>& bytes) {
  const std::string ext = Lower(fs::path(path).extension().string());
  if (bytes.size() >= 2 && bytes[0] == 0xFF && bytes[1] == 0xD8) {
    // JPEG: the end-of-image marker FFD9 must be among the last bytes.
    const size_t tail = std::min<size_t>(bytes.size(), 64);
    bool found = false;
    for (size_t i = bytes.size() - tail; i + 1 < bytes.size(); ++i) {
      if (bytes[i] == 0xFF && bytes[i + 1] == 0xD9) found = true;
    }
    if (!found) RGM_USER_ERROR << path << ": truncated JPEG file (no end-of-image marker)";
  } else if (bytes.size() >= 8 && bytes[0] == 0x89 && bytes[1] == 'P' && bytes[2] == 'N' &&
             bytes[3] == 'G') {
    const std::string iend = "IEND";
    const size_t tail = std::min<size_t>(bytes.size(), 32);
    auto it = std::search(bytes.end() - tail, bytes.end(), iend.begin(), iend.end());
    if (it == bytes.end()) RGM_USER_ERROR << path << ": truncated PNG file (no IEND chunk)";
  }
  (void)ext;
}

// The file's pixels as cv::imdecode(IMREAD_UNCHANGED) gives them: 8 or 16
// bits, colour in BGR(A) order; empty when the format is not known.
cv::Mat Decode(const std::vector<unsigned char>& bytes) {
#ifdef RGM_IMAGE_CODEC_STB
  const auto* data = bytes.data();
  const int size = static_cast<int>(bytes.size());
  int w = 0, h = 0, channels = 0;
  const bool sixteen = stbi_is_16_bit_from_memory(data, size);
  void* pixels = sixteen ? static_cast<void*>(stbi_load_16_from_memory(data, size, &w, &h, &channels, 0))
                         : static_cast<void*>(stbi_load_from_memory(data, size, &w, &h, &channels, 0));
  if (!pixels) return {};
  cv::Mat image = cv::Mat(h, w, CV_MAKETYPE(sixteen ? CV_16U : CV_8U, channels), pixels).clone();
  stbi_image_free(pixels);
  if (channels == 2) {  // grey + alpha: grey, as OpenCV reads it
    cv::Mat grey;
    cv::extractChannel(image, grey, 0);
    image = grey;
  }
  if (channels == 3) cv::cvtColor(image, image, cv::COLOR_RGB2BGR);
  if (channels == 4) cv::cvtColor(image, image, cv::COLOR_RGBA2BGRA);
  return image;
#else
  return cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
#endif
}

bool Encode(const std::string& path, const cv::Mat& image, int jpeg_quality) {
#ifdef RGM_IMAGE_CODEC_STB
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) return false;
  cv::Mat rgb;
  if (image.channels() == 3) cv::cvtColor(image, rgb, cv::COLOR_BGR2RGB);
  else rgb = image.clone();
  const std::string ext = Lower(fs::path(path).extension().string());
  if (ext == ".png") return stbi_write_png(path.c_str(), rgb.cols, rgb.rows, rgb.channels(), rgb.data, static_cast<int>(rgb.step));
  if (ext == ".jpg" || ext == ".jpeg") return stbi_write_jpg(path.c_str(), rgb.cols, rgb.rows, rgb.channels(), rgb.data, jpeg_quality);
  return false;
#else
  return cv::imwrite(path, image, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
#endif
}

}  // namespace

bool HasImageExtension(const std::string& path) {
  static const std::vector<std::string> kExt = {".jpg", ".jpeg", ".png", ".ppm", ".pgm", ".bmp",
                                                ".tif", ".tiff", ".webp"};
  const std::string ext = Lower(fs::path(path).extension().string());
  return std::find(kExt.begin(), kExt.end(), ext) != kExt.end();
}

cv::Mat ReadImage(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) RGM_USER_ERROR << path << ": image file does not exist";
  if (fs::is_directory(path, ec)) RGM_USER_ERROR << path << ": is a folder, not an image";
  std::ifstream file(path, std::ios::binary);
  if (!file) RGM_USER_ERROR << path << ": image file cannot be opened (permissions?)";
  std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(file)),
                                   std::istreambuf_iterator<char>());
  if (bytes.empty()) RGM_USER_ERROR << path << ": image file is empty";
  CheckNotTruncated(path, bytes);
  cv::Mat image = Decode(bytes);
  if (image.empty()) RGM_USER_ERROR << path << ": not a readable image (unknown or corrupt format)";
  if (image.depth() != CV_8U && image.depth() != CV_16U && image.depth() != CV_32F) {
    RGM_USER_ERROR << path << ": unsupported pixel depth";
  }
  return image;
}

cv::Mat ToRgb8(const cv::Mat& image) {
  cv::Mat eight;
  if (image.depth() == CV_16U) {
    image.convertTo(eight, CV_8U, 1.0 / 257.0);
  } else if (image.depth() == CV_32F) {
    image.convertTo(eight, CV_8U, 255.0);
  } else {
    eight = image;
  }
  cv::Mat rgb;
  switch (eight.channels()) {
    case 1: cv::cvtColor(eight, rgb, cv::COLOR_GRAY2RGB); break;
    case 3: cv::cvtColor(eight, rgb, cv::COLOR_BGR2RGB); break;
    case 4: cv::cvtColor(eight, rgb, cv::COLOR_BGRA2RGB); break;
    default: RGM_USER_ERROR << "unsupported number of image channels: " << eight.channels();
  }
  return rgb;
}

void WriteImage(const std::string& path, const cv::Mat& image, int jpeg_quality) {
  bool ok = false;
  try {
    ok = Encode(path, image, jpeg_quality);
  } catch (const cv::Exception& e) {
    ok = false;
  }
  if (!ok) RGM_USER_ERROR << path << ": cannot write image";
}

cv::Size ReadImageSize(const std::string& path) { return ReadImage(path).size(); }

std::string FileFingerprint(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::error_code ec;
  const auto bytes = fs::file_size(path, ec);
  if (!in || ec) RGM_USER_ERROR << path << ": image file does not exist or cannot be read";
  constexpr std::uintmax_t kPart = 64 << 10;
  std::string head(static_cast<size_t>(std::min(bytes, kPart)), '\0'), tail;
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  if (bytes > kPart) {
    tail.resize(static_cast<size_t>(std::min(bytes - kPart, kPart)));
    in.seekg(static_cast<std::streamoff>(bytes - tail.size()));
    in.read(tail.data(), static_cast<std::streamsize>(tail.size()));
  }
  if (!in) RGM_USER_ERROR << path << ": image file cannot be read";
  uint64_t h = kFnvOffset;
  for (const std::string* part : {&head, &tail}) h = Fnv1a(h, part->data(), part->size());
  return std::to_string(bytes) + "-" + Hex16(h);
}

std::vector<std::string> ListImages(const std::string& root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) RGM_USER_ERROR << root << ": image folder does not exist";
  std::vector<std::string> names;
  // Names relative to the folder as listed (a symbolic link keeps its own
  // name, as in COLMAP; fs::relative would resolve it to its target).
  fs::path base = fs::path(root).lexically_normal();
  while (base.has_relative_path() && base.filename().empty()) base = base.parent_path();
  for (auto it = fs::recursive_directory_iterator(root, ec); it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    if (ec) break;
    if (it->is_regular_file() && HasImageExtension(it->path().string())) {
      names.push_back(it->path().lexically_normal().lexically_relative(base).generic_string());
    }
  }
  std::sort(names.begin(), names.end());
  if (names.empty()) RGM_USER_ERROR << root << ": image folder holds no images (jpg, png, ppm, tif, ...)";
  return names;
}

}  // namespace rgm
