#include "matcher/dense_match_store.h"

#include <filesystem>
#include <fstream>
#include <functional>

#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

void WriteMat(std::ofstream& out, const cv::Mat& m) {
  const int32_t header[3] = {m.rows, m.cols, m.type()};
  out.write(reinterpret_cast<const char*>(header), sizeof(header));
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  out.write(reinterpret_cast<const char*>(c.data), static_cast<std::streamsize>(c.total() * c.elemSize()));
}

bool ReadMat(std::ifstream& in, cv::Mat* m) {
  int32_t header[3];
  if (!in.read(reinterpret_cast<char*>(header), sizeof(header))) return false;
  if (header[0] < 0 || header[1] < 0 || header[0] > 100000 || header[1] > 100000) return false;
  m->create(header[0], header[1], header[2]);
  return static_cast<bool>(in.read(reinterpret_cast<char*>(m->data), static_cast<std::streamsize>(m->total() * m->elemSize())));
}

}  // namespace

StoredDenseMatcher::StoredDenseMatcher(DenseMatcherInterface* inner, std::string folder)
    : inner_(inner), folder_(std::move(folder)) {
  std::error_code ec;
  fs::create_directories(folder_, ec);
  if (!fs::is_directory(folder_)) RGM_USER_ERROR << folder_ << ": cannot create the dense-match folder";
}

DenseMatch StoredDenseMatcher::Match(const ImageView& a, const ImageView& b) {
  // Unnamed images (an aligned pair's canvases) are new pixels every time: not stored.
  if (a.name.empty() || b.name.empty()) return inner_->Match(a, b);
  const size_t key = std::hash<std::string>()(a.name + "\n" + b.name + "\n" + inner_->Describe());
  const fs::path path = fs::path(folder_) / (std::to_string(key) + ".dense");
  {
    std::ifstream in(path, std::ios::binary);
    DenseMatch m;
    if (in && ReadMat(in, &m.flow_ab) && ReadMat(in, &m.certainty_ab) && ReadMat(in, &m.flow_ba) &&
        ReadMat(in, &m.certainty_ba) && in.read(reinterpret_cast<char*>(&m.scale_a), sizeof(double)) &&
        in.read(reinterpret_cast<char*>(&m.scale_b), sizeof(double))) {
      ++hits_;
      return m;
    }
  }
  DenseMatch m = inner_->Match(a, b);
  m.MakeFullResolution();  // the stored form
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    WriteMat(out, m.flow_ab);
    WriteMat(out, m.certainty_ab);
    WriteMat(out, m.flow_ba);
    WriteMat(out, m.certainty_ba);
    out.write(reinterpret_cast<const char*>(&m.scale_a), sizeof(double));
    out.write(reinterpret_cast<const char*>(&m.scale_b), sizeof(double));
    if (!out) RGM_USER_ERROR << tmp.string() << ": cannot write the dense match";
  }
  fs::rename(tmp, path);
  return m;
}

}  // namespace rgm
