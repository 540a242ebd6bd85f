#include "matcher/dense_match_store.h"

#include <cstring>
#include <filesystem>
#include <fstream>

#include "util/hash.h"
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

std::string StoredDenseMatcher::PathOf(const std::string& name_a, const std::string& name_b) const {
  const uint64_t key = Fnv1aField(Fnv1aField(Fnv1aField(kFnvOffset, name_a), name_b), inner_->Fingerprint());
  return (fs::path(folder_) / (Hex16(key) + ".dense")).string();
}

namespace {

constexpr char kMagic[8] = {'R', 'G', 'M', 'D', 'E', 'N', 'S', '2'};

// Every map the match has (full-resolution or working, as the inner matcher
// made it: a reused match gives the same look-ups as the first), its sizes
// and scales.
void WriteMatch(std::ofstream& out, const DenseMatch& m) {
  out.write(kMagic, sizeof(kMagic));
  for (const cv::Mat* mat : {&m.flow_ab, &m.certainty_ab, &m.flow_ba, &m.certainty_ba, &m.work_flow_ab,
                             &m.work_certainty_ab, &m.work_flow_ba, &m.work_certainty_ba}) {
    WriteMat(out, *mat);
  }
  for (const cv::Size* size : {&m.size_a, &m.size_b, &m.work_a, &m.work_b}) {
    const int32_t wh[2] = {size->width, size->height};
    out.write(reinterpret_cast<const char*>(wh), sizeof(wh));
  }
  out.write(reinterpret_cast<const char*>(&m.scale_a), sizeof(double));
  out.write(reinterpret_cast<const char*>(&m.scale_b), sizeof(double));
}

bool ReadMatch(std::ifstream& in, DenseMatch* m) {
  char magic[sizeof(kMagic)];
  if (!in.read(magic, sizeof(magic)) || std::memcmp(magic, kMagic, sizeof(kMagic)) != 0) return false;
  for (cv::Mat* mat : {&m->flow_ab, &m->certainty_ab, &m->flow_ba, &m->certainty_ba, &m->work_flow_ab,
                       &m->work_certainty_ab, &m->work_flow_ba, &m->work_certainty_ba}) {
    if (!ReadMat(in, mat)) return false;
  }
  for (cv::Size* size : {&m->size_a, &m->size_b, &m->work_a, &m->work_b}) {
    int32_t wh[2];
    if (!in.read(reinterpret_cast<char*>(wh), sizeof(wh))) return false;
    *size = cv::Size(wh[0], wh[1]);
  }
  return in.read(reinterpret_cast<char*>(&m->scale_a), sizeof(double)) &&
         in.read(reinterpret_cast<char*>(&m->scale_b), sizeof(double));
}

}  // namespace

DenseMatch StoredDenseMatcher::Match(const ImageView& a, const ImageView& b) {
  // Unnamed images (an aligned pair's canvases) are new pixels every time: not stored.
  if (a.name.empty() || b.name.empty()) return inner_->Match(a, b);
  const fs::path path = PathOf(a.name, b.name);
  {
    std::ifstream in(path, std::ios::binary);
    DenseMatch m;
    if (in && ReadMatch(in, &m)) {
      ++hits_;
      return m;
    }
  }
  DenseMatch m = inner_->Match(a, b);
  if (m.canvas) m.MakeFullResolution();  // a composed match is stored as its maps
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    WriteMatch(out, m);
    if (!out) RGM_USER_ERROR << tmp.string() << ": cannot write the dense match";
  }
  fs::rename(tmp, path);
  return m;
}

}  // namespace rgm
