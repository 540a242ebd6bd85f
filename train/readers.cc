#include "train/readers.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgproc.hpp>
#include <regex>

#include "matcher/flow_io.h"
#include "sfm/model_io.h"
#include "synth/renderer.h"
#include "util/image_io.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

cv::Mat ReadRgb(const std::string& path) {
  cv::Mat bgr = ReadImage(path);
  if (bgr.depth() == CV_16U) bgr.convertTo(bgr, CV_8U, 1.0 / 257);
  cv::Mat rgb;
  if (bgr.channels() == 1) {
    cv::cvtColor(bgr, rgb, cv::COLOR_GRAY2RGB);
  } else if (bgr.channels() == 4) {
    cv::cvtColor(bgr, rgb, cv::COLOR_BGRA2RGB);
  } else {
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  }
  return rgb;
}

// Sorted regular files under `dir` (recursively) whose name matches.
std::vector<fs::path> FindFiles(const fs::path& dir, const std::regex& name) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (auto it = fs::recursive_directory_iterator(dir, ec); it != fs::recursive_directory_iterator(); ++it) {
    if (it->is_regular_file() && std::regex_match(it->path().filename().string(), name)) out.push_back(it->path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

FlowSample Dense(const std::string& a, const std::string& b, cv::Mat flow) {
  FlowSample s;
  s.image0 = ReadRgb(a);
  s.image1 = ReadRgb(b);
  if (flow.channels() == 3) {
    std::vector<cv::Mat> c;
    cv::split(flow, c);
    cv::merge(std::vector<cv::Mat>{c[0], c[1]}, flow);
  }
  s.flow = flow;
  s.valid = cv::Mat::ones(flow.size(), CV_8U);
  for (int y = 0; y < flow.rows; ++y)
    for (int x = 0; x < flow.cols; ++x) {
      const cv::Vec2f f = flow.at<cv::Vec2f>(y, x);
      if (!std::isfinite(f[0]) || !std::isfinite(f[1]) || std::abs(f[0]) > 1e4 || std::abs(f[1]) > 1e4) {
        s.valid.at<uint8_t>(y, x) = 0;
        s.flow.at<cv::Vec2f>(y, x) = cv::Vec2f(0, 0);
      }
    }
  if (s.image0.size() != flow.size()) RGM_USER_ERROR << a << ": image and flow sizes differ";
  return s;
}

struct Triple {
  std::string a, b, flow;
};

// Readers whose pairs are (image, image, flow file) triples.
class TripleReader : public DatasetReader {
 public:
  TripleReader(std::string name, std::string root, SpatialAugmentOptions spatial, bool augment,
               std::vector<Triple> triples, bool kitti)
      : DatasetReader(std::move(name), std::move(root), spatial, augment), triples_(std::move(triples)), kitti_(kitti) {
    if (triples_.empty()) RGM_USER_ERROR << root_ << ": no " << name_ << " pairs found (see train/readers.h for the layout)";
  }
  size_t size() const override { return triples_.size(); }
  FlowSample Load(size_t i, std::mt19937&) const override {
    const Triple& t = triples_.at(i);
    if (kitti_) {
      FlowSample s;
      s.image0 = ReadRgb(t.a);
      s.image1 = ReadRgb(t.b);
      s.flow = ReadKittiFlow(t.flow, &s.valid);
      return s;
    }
    cv::Mat flow = fs::path(t.flow).extension() == ".pfm" ? ReadPfm(t.flow) : ReadFlo(t.flow);
    return Dense(t.a, t.b, flow);
  }

 private:
  std::vector<Triple> triples_;
  bool kitti_;
};

// The triples (f, pair_of(f), flow_of(f)) for every file f under `dir` whose
// name matches, where the second image and the flow file both exist.
template <typename PairOf, typename FlowOf>
void AddTriples(const fs::path& dir, const std::regex& name, PairOf pair_of, FlowOf flow_of, std::vector<Triple>* t) {
  for (const auto& f : FindFiles(dir, name)) {
    const fs::path b = pair_of(f), flow = flow_of(f);
    if (fs::exists(b) && fs::exists(flow)) t->push_back({f.string(), b.string(), flow.string()});
  }
}

// `f` with its last `n` characters replaced by `suffix`.
fs::path ReplaceTail(const fs::path& f, size_t n, const std::string& suffix) {
  const std::string s = f.string();
  return s.substr(0, s.size() - n) + suffix;
}

std::string Padded(int n, int width) {
  std::string s = std::to_string(n);
  return std::string(std::max(0, width - static_cast<int>(s.size())), '0') + s;
}

std::vector<Triple> ChairsTriples(const fs::path& root) {
  std::vector<Triple> t;
  // The release's NNNNN_img1.ppm / _img2.ppm / _flow.flo, and the NNNNNNN-img0 / -img1 / -gt.flo of samples.
  AddTriples(
      root, std::regex(R"((.+)_img1\.ppm)"), [](const fs::path& f) { return ReplaceTail(f, 9, "_img2.ppm"); },
      [](const fs::path& f) { return ReplaceTail(f, 9, "_flow.flo"); }, &t);
  AddTriples(
      root, std::regex(R"((.+)-img0\.ppm)"), [](const fs::path& f) { return ReplaceTail(f, 9, "-img1.ppm"); },
      [](const fs::path& f) { return ReplaceTail(f, 9, "-gt.flo"); }, &t);
  return t;
}

std::vector<Triple> ThingsTriples(const fs::path& root) {
  std::vector<Triple> t;
  const fs::path frames = root / "frames_cleanpass" / "TRAIN";
  AddTriples(
      frames, std::regex(R"(\d{4}\.png)"),
      [](const fs::path& f) { return f.parent_path() / (Padded(std::stoi(f.stem().string()) + 1, 4) + ".png"); },
      [&](const fs::path& f) -> fs::path {
        // frames_cleanpass/TRAIN/A/0000/left -> optical_flow/TRAIN/A/0000/into_future/left
        if (f.parent_path().filename() != "left") return {};
        const fs::path rel = fs::relative(f.parent_path().parent_path(), frames);
        return root / "optical_flow" / "TRAIN" / rel / "into_future" / "left" /
               ("OpticalFlowIntoFuture_" + Padded(std::stoi(f.stem().string()), 4) + "_L.pfm");
      },
      &t);
  return t;
}

std::vector<Triple> SintelTriples(const fs::path& root) {
  std::vector<Triple> t;
  AddTriples(
      root / "training" / "clean", std::regex(R"(frame_\d{4}\.png)"),
      [](const fs::path& f) {
        return f.parent_path() / ("frame_" + Padded(std::stoi(f.stem().string().substr(6)) + 1, 4) + ".png");
      },
      [&](const fs::path& f) {
        return root / "training" / "flow" / f.parent_path().filename() / (f.stem().string() + ".flo");
      },
      &t);
  return t;
}

std::vector<Triple> KittiTriples(const fs::path& root) {
  std::vector<Triple> t;
  const fs::path images = root / "training" / "image_2";
  AddTriples(
      images, std::regex(R"(\d{6}_10\.png)"),
      [&](const fs::path& f) { return images / (f.stem().string().substr(0, 6) + "_11.png"); },
      [&](const fs::path& f) { return root / "training" / "flow_occ" / (f.stem().string().substr(0, 6) + "_10.png"); },
      &t);
  return t;
}

// ---- TartanAir ----

struct TartanAirTrajectory {
  std::vector<std::string> images, depths;
  std::vector<PinholeCamera> cameras;
};

PinholeCamera TartanAirCamera(const std::vector<double>& pose) {
  // pose_left.txt: tx ty tz qx qy qz qw, world_from_body in NED (x forward,
  // y right, z down). Camera axes in body axes: x_c = y_b, y_c = z_b, z_c = x_b.
  const Eigen::Quaterniond q(pose[6], pose[3], pose[4], pose[5]);
  Eigen::Matrix3d body_from_cam;
  body_from_cam << 0, 0, 1, 1, 0, 0, 0, 1, 0;
  const Eigen::Matrix3d world_from_cam = q.normalized().toRotationMatrix() * body_from_cam;
  PinholeCamera c;
  c.width = 640, c.height = 480;
  c.fx = c.fy = 320, c.cx = 320, c.cy = 240;
  c.R = world_from_cam.transpose();
  c.t = -c.R * Eigen::Vector3d(pose[0], pose[1], pose[2]);
  return c;
}

class TartanAirReader : public DatasetReader {
 public:
  TartanAirReader(std::string root, SpatialAugmentOptions spatial, bool augment)
      : DatasetReader("tartanair", std::move(root), spatial, augment) {
    for (const auto& pose_file : FindFiles(root_, std::regex("pose_left\\.txt"))) {
      const fs::path dir = pose_file.parent_path();
      TartanAirTrajectory t;
      std::ifstream in(pose_file);
      std::vector<double> v(7);
      int line = 0;
      std::string text;
      while (std::getline(in, text)) {
        if (text.empty()) continue;
        std::istringstream s(text);
        for (double& x : v) {
          if (!(s >> x)) RGM_USER_ERROR << pose_file.string() << ":" << line + 1 << ": expected tx ty tz qx qy qz qw";
        }
        const std::string id = Padded(line, 6);
        t.images.push_back((dir / "image_left" / (id + "_left.png")).string());
        t.depths.push_back((dir / "depth_left" / (id + "_left_depth.npy")).string());
        t.cameras.push_back(TartanAirCamera(v));
        ++line;
      }
      if (t.images.size() > kMinInterval) trajectories_.push_back(std::move(t));
    }
    for (size_t k = 0; k < trajectories_.size(); ++k) {
      for (size_t i = 0; i + kMinInterval < trajectories_[k].images.size(); ++i) starts_.emplace_back(k, i);
    }
    if (starts_.empty()) {
      RGM_USER_ERROR << root_ << ": no TartanAir trajectory (image_left/, depth_left/, pose_left.txt) with more than "
                     << kMinInterval << " frames";
    }
  }
  size_t size() const override { return starts_.size(); }
  // TartanAir Sampled: the target is 15-30 frames after the reference (as
  // far as the trajectory goes).
  FlowSample Load(size_t index, std::mt19937& rng) const override {
    const auto [k, i] = starts_.at(index);
    const TartanAirTrajectory& t = trajectories_[k];
    const size_t last = std::min(t.images.size() - 1, i + kMaxInterval);
    const size_t j = std::uniform_int_distribution<size_t>(i + kMinInterval, last)(rng);
    return LoadPair(t, i, j);
  }
  static FlowSample LoadPair(const TartanAirTrajectory& t, size_t i, size_t j) {
    const cv::Mat di = ReadNpy(t.depths[i]), dj = ReadNpy(t.depths[j]);
    FlowSample s;
    s.image0 = ReadRgb(t.images[i]);
    s.image1 = ReadRgb(t.images[j]);
    cv::Mat front_i, front_j;
    s.flow = FlowFromDepth(di, t.cameras[i], t.cameras[j], &front_i);
    const cv::Mat back = FlowFromDepth(dj, t.cameras[j], t.cameras[i], &front_j);
    s.valid = ForwardBackwardValid(s.flow, back) & front_i;
    return s;
  }
  static constexpr size_t kMinInterval = 15, kMaxInterval = 30;

 private:
  std::vector<TartanAirTrajectory> trajectories_;
  std::vector<std::pair<size_t, size_t>> starts_;
};

// ---- MegaDepth-style ----

class MegaDepthReader : public DatasetReader {
 public:
  MegaDepthReader(std::string root, SpatialAugmentOptions spatial, bool augment)
      : DatasetReader("megadepth", std::move(root), spatial, augment) {
    const fs::path sparse = fs::path(root_) / "sparse";
    if (!fs::is_directory(sparse)) RGM_USER_ERROR << root_ << ": no sparse/ COLMAP model (MegaDepth layout)";
    const Model model = ReadModel(sparse.string());
    for (const auto& [id, im] : model.images) {
      const Camera& c = model.cameras.at(im.camera_id);
      const auto model_id = static_cast<CameraModelId>(c.model_id);
      if (model_id != CameraModelId::kPinhole && model_id != CameraModelId::kSimplePinhole) {
        RGM_USER_ERROR << sparse.string() << ": camera " << c.camera_id
                       << " is not PINHOLE/SIMPLE_PINHOLE (MegaDepth images are undistorted)";
      }
      const fs::path image = fs::path(root_) / "images" / im.name;
      const fs::path stem = fs::path(root_) / "depths" / fs::path(im.name).stem();
      const std::string depth = fs::exists(stem.string() + ".npy") ? stem.string() + ".npy" : stem.string() + ".pfm";
      if (!fs::exists(image) || !fs::exists(depth)) continue;
      PinholeCamera p;
      p.width = static_cast<int>(c.width), p.height = static_cast<int>(c.height);
      const Eigen::Matrix3d K = c.CalibrationMatrix();
      // COLMAP puts the first pixel's centre at 0.5; our cameras at 0.
      p.fx = K(0, 0), p.fy = K(1, 1), p.cx = K(0, 2) - 0.5, p.cy = K(1, 2) - 0.5;
      p.R = im.R();
      p.t = im.tvec;
      views_.push_back({image.string(), depth, p});
    }
    if (views_.size() < 2) RGM_USER_ERROR << root_ << ": fewer than 2 images with depths (images/, depths/)";
    for (size_t i = 0; i < views_.size(); ++i)
      for (size_t j = 0; j < views_.size(); ++j)
        if (i != j) pairs_.emplace_back(i, j);
  }
  size_t size() const override { return pairs_.size(); }
  FlowSample Load(size_t index, std::mt19937& rng) const override {
    // Pairs outside the overlap range are replaced by random others (a few tries).
    for (int attempt = 0;; ++attempt) {
      const auto [i, j] = pairs_.at(index);
      FlowSample s = LoadPair(views_[i], views_[j]);
      const double overlap = cv::countNonZero(s.valid) / static_cast<double>(s.valid.total());
      if ((overlap >= kMinOverlap && overlap <= kMaxOverlap) || attempt >= 10) return s;
      index = std::uniform_int_distribution<size_t>(0, pairs_.size() - 1)(rng);
    }
  }
  struct View {
    std::string image, depth;
    PinholeCamera camera;
  };
  static cv::Mat ReadDepth(const std::string& path) {
    return fs::path(path).extension() == ".npy" ? ReadNpy(path) : ReadPfm(path);
  }
  // Sparse ground truth: pixels with depth whose projection lands on a target
  // pixel of consistent depth (within 5 %).
  static FlowSample LoadPair(const View& a, const View& b) {
    const cv::Mat da = ReadDepth(a.depth), db = ReadDepth(b.depth);
    FlowSample s;
    s.image0 = ReadRgb(a.image);
    s.image1 = ReadRgb(b.image);
    s.flow = FlowFromDepth(da, a.camera, b.camera);
    s.valid = cv::Mat::zeros(da.size(), CV_8U);
    for (int y = 0; y < da.rows; ++y) {
      for (int x = 0; x < da.cols; ++x) {
        const float z = da.at<float>(y, x);
        if (!(z > 0)) continue;
        const Eigen::Vector3d X = a.camera.Unproject(Eigen::Vector2d(x, y), z);
        Eigen::Vector2d p;
        double zb;
        if (!b.camera.Project(X, &p, &zb)) continue;
        const int u = static_cast<int>(std::lround(p.x())), v = static_cast<int>(std::lround(p.y()));
        if (u < 0 || v < 0 || u >= db.cols || v >= db.rows) continue;
        const float zt = db.at<float>(v, u);
        if (zt > 0 && std::abs(zt - zb) < 0.05 * zt) s.valid.at<uint8_t>(y, x) = 1;
      }
    }
    return s;
  }
  static constexpr double kMinOverlap = 0.1, kMaxOverlap = 0.7;

 private:
  std::vector<View> views_;
  std::vector<std::pair<size_t, size_t>> pairs_;
};

}  // namespace

FlowSample DatasetReader::Sample(std::mt19937& rng) {
  const size_t i = std::uniform_int_distribution<size_t>(0, size() - 1)(rng);
  FlowSample s = SpatialAugment(Load(i, rng), rng, spatial_);
  if (augment_) PhotometricAugment(s, rng);
  return s;
}

std::shared_ptr<DatasetReader> MakeDatasetReader(const std::string& kind, const std::string& root,
                                                 SpatialAugmentOptions spatial, bool augment) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) RGM_USER_ERROR << root << ": " << kind << " dataset folder does not exist";
  spatial.sparse = kind == "kitti" || kind == "megadepth";
  if (kind == "chairs") return std::make_shared<TripleReader>(kind, root, spatial, augment, ChairsTriples(root), false);
  if (kind == "things") return std::make_shared<TripleReader>(kind, root, spatial, augment, ThingsTriples(root), false);
  if (kind == "sintel") return std::make_shared<TripleReader>(kind, root, spatial, augment, SintelTriples(root), false);
  if (kind == "kitti") return std::make_shared<TripleReader>(kind, root, spatial, augment, KittiTriples(root), true);
  if (kind == "tartanair") return std::make_shared<TartanAirReader>(root, spatial, augment);
  if (kind == "megadepth") return std::make_shared<MegaDepthReader>(root, spatial, augment);
  RGM_USER_ERROR << "unknown dataset '" << kind << "' (chairs, things, sintel, kitti, tartanair, megadepth)";
  return nullptr;
}

cv::Mat ReadNpy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": cannot open";
  char magic[6];
  in.read(magic, 6);
  if (!in || std::string(magic, 6) != "\x93NUMPY") RGM_USER_ERROR << path << ": not a .npy file";
  uint8_t version[2];
  in.read(reinterpret_cast<char*>(version), 2);
  uint32_t header_len = 0;
  if (version[0] == 1) {
    uint16_t n;
    in.read(reinterpret_cast<char*>(&n), 2);
    header_len = n;
  } else {
    in.read(reinterpret_cast<char*>(&header_len), 4);
  }
  std::string header(header_len, '\0');
  in.read(header.data(), header_len);
  std::smatch m;
  if (header.find("'<f4'") == std::string::npos || header.find("'fortran_order': False") == std::string::npos ||
      !std::regex_search(header, m, std::regex(R"('shape': \((\d+), (\d+)\))"))) {
    RGM_USER_ERROR << path << ": expected a 2-D little-endian float32 C-order array, header " << header;
  }
  cv::Mat out(std::stoi(m[1]), std::stoi(m[2]), CV_32F);
  in.read(reinterpret_cast<char*>(out.data), static_cast<std::streamsize>(out.total() * 4));
  if (!in) RGM_USER_ERROR << path << ": truncated .npy file";
  return out;
}

void WriteNpy(const std::string& path, const cv::Mat& m) {
  RGM_CHECK(m.type() == CV_32F && m.isContinuous()) << "WriteNpy: continuous CV_32F only";
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(m.rows) + ", " +
                       std::to_string(m.cols) + "), }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::ofstream out(path, std::ios::binary);
  if (!out) RGM_USER_ERROR << path << ": cannot write";
  out.write("\x93NUMPY\x01\x00", 8);
  const uint16_t n = static_cast<uint16_t>(header.size());
  out.write(reinterpret_cast<const char*>(&n), 2);
  out << header;
  out.write(reinterpret_cast<const char*>(m.data), static_cast<std::streamsize>(m.total() * 4));
}

}  // namespace rgm
