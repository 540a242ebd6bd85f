#include "sfm/model_io.h"

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

template <typename T>
T Read(std::ifstream& in, const std::string& path) {
  T v;
  in.read(reinterpret_cast<char*>(&v), sizeof(T));
  if (!in) RGM_USER_ERROR << path << ": truncated model file";
  return v;
}

void ReadCamerasBinary(const std::string& path, Model* m) {
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": cannot read";
  const uint64_t n = Read<uint64_t>(in, path);
  for (uint64_t i = 0; i < n; ++i) {
    Camera c;
    c.camera_id = Read<int32_t>(in, path);
    c.model_id = Read<int32_t>(in, path);
    c.width = static_cast<int64_t>(Read<uint64_t>(in, path));
    c.height = static_cast<int64_t>(Read<uint64_t>(in, path));
    c.params.resize(CameraModelById(c.model_id).num_params);
    for (double& p : c.params) p = Read<double>(in, path);
    m->cameras[c.camera_id] = c;
  }
}

void ReadImagesBinary(const std::string& path, Model* m) {
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": cannot read";
  const uint64_t n = Read<uint64_t>(in, path);
  for (uint64_t i = 0; i < n; ++i) {
    ModelImage im;
    im.image_id = Read<uint32_t>(in, path);
    for (int k = 0; k < 4; ++k) im.qvec[k] = Read<double>(in, path);
    for (int k = 0; k < 3; ++k) im.tvec[k] = Read<double>(in, path);
    im.camera_id = Read<uint32_t>(in, path);
    char ch;
    while ((ch = Read<char>(in, path)) != '\0') im.name += ch;
    im.num_points2D = static_cast<int64_t>(Read<uint64_t>(in, path));
    for (int64_t k = 0; k < im.num_points2D; ++k) {
      Read<double>(in, path);
      Read<double>(in, path);
      if (Read<int64_t>(in, path) != -1) ++im.num_points3D;
    }
    m->images[im.image_id] = im;
  }
}

void ReadPointsBinary(const std::string& path, Model* m) {
  std::ifstream in(path, std::ios::binary);
  if (!in) RGM_USER_ERROR << path << ": cannot read";
  const uint64_t n = Read<uint64_t>(in, path);
  m->points.reserve(n);
  for (uint64_t i = 0; i < n; ++i) {
    ModelPoint p;
    Read<uint64_t>(in, path);
    for (int k = 0; k < 3; ++k) p.xyz[k] = Read<double>(in, path);
    for (int k = 0; k < 3; ++k) Read<uint8_t>(in, path);
    p.error = Read<double>(in, path);
    p.track_length = static_cast<int64_t>(Read<uint64_t>(in, path));
    for (int64_t k = 0; k < p.track_length; ++k) {
      Read<int32_t>(in, path);
      Read<int32_t>(in, path);
    }
    m->points.push_back(p);
  }
}

std::vector<std::string> DataLines(const std::string& path) {
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": cannot read";
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    lines.push_back(line);
  }
  return lines;
}

void ReadCamerasText(const std::string& path, Model* m) {
  for (const std::string& line : DataLines(path)) {
    std::istringstream s(line);
    Camera c;
    std::string model;
    if (!(s >> c.camera_id >> model >> c.width >> c.height)) RGM_USER_ERROR << path << ": bad camera line: " << line;
    c.model_id = static_cast<int>(CameraModelByName(model).id);
    double p;
    while (s >> p) c.params.push_back(p);
    if (static_cast<int>(c.params.size()) != CameraModelById(c.model_id).num_params) {
      RGM_USER_ERROR << path << ": wrong parameter count for camera " << c.camera_id;
    }
    m->cameras[c.camera_id] = c;
  }
}

void ReadImagesText(const std::string& path, Model* m) {
  // Two lines per image; the second (points) may be empty, which DataLines
  // drops, so read the raw file instead.
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": cannot read";
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    ModelImage im;
    if (!(s >> im.image_id >> im.qvec[0] >> im.qvec[1] >> im.qvec[2] >> im.qvec[3] >> im.tvec[0] >> im.tvec[1] >>
          im.tvec[2] >> im.camera_id >> im.name)) {
      RGM_USER_ERROR << path << ": bad image line: " << line;
    }
    std::string points;
    std::getline(in, points);
    std::istringstream ps(points);
    double x, y;
    int64_t id;
    while (ps >> x >> y >> id) {
      ++im.num_points2D;
      if (id != -1) ++im.num_points3D;
    }
    m->images[im.image_id] = im;
  }
}

void ReadPointsText(const std::string& path, Model* m) {
  for (const std::string& line : DataLines(path)) {
    std::istringstream s(line);
    int64_t id;
    int r, g, b;
    ModelPoint p;
    if (!(s >> id >> p.xyz[0] >> p.xyz[1] >> p.xyz[2] >> r >> g >> b >> p.error)) {
      RGM_USER_ERROR << path << ": bad point line";
    }
    int64_t image, idx;
    while (s >> image >> idx) ++p.track_length;
    m->points.push_back(p);
  }
}

}  // namespace

Eigen::Matrix3d ModelImage::R() const {
  return Eigen::Quaterniond(qvec[0], qvec[1], qvec[2], qvec[3]).normalized().toRotationMatrix();
}

Model ReadModel(const std::string& path) {
  Model m;
  const fs::path p(path);
  std::error_code ec;
  if (!fs::is_directory(p, ec)) RGM_USER_ERROR << path << ": model folder does not exist";
  if (fs::exists(p / "cameras.bin")) {
    ReadCamerasBinary((p / "cameras.bin").string(), &m);
    ReadImagesBinary((p / "images.bin").string(), &m);
    ReadPointsBinary((p / "points3D.bin").string(), &m);
  } else if (fs::exists(p / "cameras.txt")) {
    ReadCamerasText((p / "cameras.txt").string(), &m);
    ReadImagesText((p / "images.txt").string(), &m);
    if (fs::exists(p / "points3D.txt")) ReadPointsText((p / "points3D.txt").string(), &m);
  } else {
    RGM_USER_ERROR << path << ": no COLMAP model here (cameras.bin or cameras.txt)";
  }
  return m;
}

void WriteTextModel(const Model& m, const std::string& path) {
  fs::create_directories(path);
  std::ofstream cams(fs::path(path) / "cameras.txt");
  cams << "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n";
  cams << std::setprecision(17);
  for (const auto& [id, c] : m.cameras) {
    cams << id << " " << CameraModelById(c.model_id).name << " " << c.width << " " << c.height;
    for (double p : c.params) cams << " " << p;
    cams << "\n";
  }
  std::ofstream ims(fs::path(path) / "images.txt");
  ims << "# Image list with two lines of data per image:\n"
         "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n";
  ims << std::setprecision(17);
  for (const auto& [id, im] : m.images) {
    ims << id << " " << im.qvec[0] << " " << im.qvec[1] << " " << im.qvec[2] << " " << im.qvec[3] << " " << im.tvec[0]
        << " " << im.tvec[1] << " " << im.tvec[2] << " " << im.camera_id << " " << im.name << "\n\n";
  }
  std::ofstream pts(fs::path(path) / "points3D.txt");
  pts << "# 3D point list with one line of data per point:\n"
         "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
  if (!cams || !ims || !pts) RGM_USER_ERROR << path << ": cannot write model";
}

ModelSummary Summarise(const Model& m) {
  ModelSummary s;
  s.num_images = static_cast<int64_t>(m.images.size());
  s.num_points = static_cast<int64_t>(m.points.size());
  double track = 0, error = 0;
  for (const auto& p : m.points) {
    track += p.track_length;
    error += p.error;
  }
  if (s.num_points > 0) {
    s.mean_track_length = track / s.num_points;
    s.mean_reprojection_error = error / s.num_points;
  }
  int64_t obs = 0;
  for (const auto& [id, im] : m.images) obs += im.num_points3D;
  if (s.num_images > 0) s.mean_observations_per_image = static_cast<double>(obs) / s.num_images;
  return s;
}

std::string LargestModel(const std::string& sparse_path) {
  std::string best;
  int64_t best_images = -1;
  std::error_code ec;
  if (!fs::is_directory(sparse_path, ec)) return best;
  for (const auto& entry : fs::directory_iterator(sparse_path)) {
    if (!entry.is_directory()) continue;
    if (!fs::exists(entry.path() / "cameras.bin") && !fs::exists(entry.path() / "cameras.txt")) continue;
    const Model m = ReadModel(entry.path().string());
    if (static_cast<int64_t>(m.images.size()) > best_images) {
      best_images = static_cast<int64_t>(m.images.size());
      best = entry.path().string();
    }
  }
  return best;
}

}  // namespace rgm
