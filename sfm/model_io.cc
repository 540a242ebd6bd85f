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

// A COLMAP binary model file, read value by value; a short file is a
// UserError naming it.
class BinaryFile {
 public:
  explicit BinaryFile(const std::string& path) : path_(path), in_(path, std::ios::binary) {
    if (!in_) RGM_USER_ERROR << path << ": cannot read";
  }
  template <typename T>
  T Get() {
    T v;
    in_.read(reinterpret_cast<char*>(&v), sizeof(T));
    if (!in_) RGM_USER_ERROR << path_ << ": truncated model file";
    return v;
  }

 private:
  std::string path_;
  std::ifstream in_;
};

// The file's record count, then `read_one(file)` for each record.
template <typename F>
void ForEachRecord(const std::string& path, F read_one) {
  BinaryFile file(path);
  const uint64_t n = file.Get<uint64_t>();
  for (uint64_t i = 0; i < n; ++i) read_one(file);
}

void ReadCamerasBinary(const std::string& path, Model* m) {
  ForEachRecord(path, [&](BinaryFile& f) {
    Camera c;
    c.camera_id = f.Get<int32_t>();
    c.model_id = f.Get<int32_t>();
    c.width = static_cast<int64_t>(f.Get<uint64_t>());
    c.height = static_cast<int64_t>(f.Get<uint64_t>());
    c.params.resize(CameraModelById(c.model_id).num_params);
    for (double& p : c.params) p = f.Get<double>();
    m->cameras[c.camera_id] = c;
  });
}

void ReadImagesBinary(const std::string& path, Model* m) {
  ForEachRecord(path, [&](BinaryFile& f) {
    ModelImage im;
    im.image_id = f.Get<uint32_t>();
    for (int k = 0; k < 4; ++k) im.qvec[k] = f.Get<double>();
    for (int k = 0; k < 3; ++k) im.tvec[k] = f.Get<double>();
    im.camera_id = f.Get<uint32_t>();
    char ch;
    while ((ch = f.Get<char>()) != '\0') im.name += ch;
    im.num_points2D = static_cast<int64_t>(f.Get<uint64_t>());
    im.points2D.resize(im.num_points2D);
    im.point3D_ids.resize(im.num_points2D);
    for (int64_t k = 0; k < im.num_points2D; ++k) {
      im.points2D[k].x() = f.Get<double>();
      im.points2D[k].y() = f.Get<double>();
      im.point3D_ids[k] = f.Get<int64_t>();
      if (im.point3D_ids[k] != -1) ++im.num_points3D;
    }
    m->images[im.image_id] = im;
  });
}

void ReadPointsBinary(const std::string& path, Model* m) {
  ForEachRecord(path, [&](BinaryFile& f) {
    ModelPoint p;
    p.point3D_id = static_cast<int64_t>(f.Get<uint64_t>());
    for (int k = 0; k < 3; ++k) p.xyz[k] = f.Get<double>();
    for (int k = 0; k < 3; ++k) p.rgb[k] = f.Get<uint8_t>();
    p.error = f.Get<double>();
    p.track_length = static_cast<int64_t>(f.Get<uint64_t>());
    for (int64_t k = 0; k < p.track_length; ++k) {
      const int32_t image_id = f.Get<int32_t>();
      p.track.emplace_back(image_id, f.Get<int32_t>());
    }
    m->points.push_back(p);
  });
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
      im.points2D.emplace_back(x, y);
      im.point3D_ids.push_back(id);
      if (id != -1) ++im.num_points3D;
    }
    m->images[im.image_id] = im;
  }
}

void ReadPointsText(const std::string& path, Model* m) {
  for (const std::string& line : DataLines(path)) {
    std::istringstream s(line);
    int r, g, b;
    ModelPoint p;
    if (!(s >> p.point3D_id >> p.xyz[0] >> p.xyz[1] >> p.xyz[2] >> r >> g >> b >> p.error)) {
      RGM_USER_ERROR << path << ": bad point line";
    }
    p.rgb = Eigen::Vector3i(r, g, b);
    int64_t image, idx;
    while (s >> image >> idx) {
      ++p.track_length;
      p.track.emplace_back(image, static_cast<int>(idx));
    }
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

namespace {

// A model written to a folder replaces the one there, in either format: the
// reader takes .bin before .txt, and COLMAP 4 takes the poses of frames.bin
// (rigs.bin, frames.bin beside the usual files) over those of images.bin, so
// a file left from the old model would shadow the new one. Without rigs and
// frames files COLMAP 4 makes one rig per camera and one frame per image.
void ClearModelFolder(const std::string& path) {
  fs::create_directories(path);
  std::error_code ec;
  for (const char* name : {"cameras", "images", "points3D", "rigs", "frames"}) {
    for (const char* ext : {".bin", ".txt"}) fs::remove(fs::path(path) / (std::string(name) + ext), ec);
  }
}

}  // namespace

void WriteTextModel(const Model& m, const std::string& path) {
  ClearModelFolder(path);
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
        << " " << im.tvec[1] << " " << im.tvec[2] << " " << im.camera_id << " " << im.name << "\n";
    for (size_t k = 0; k < im.points2D.size(); ++k) {
      ims << (k ? " " : "") << im.points2D[k].x() << " " << im.points2D[k].y() << " "
          << (k < im.point3D_ids.size() ? im.point3D_ids[k] : -1);
    }
    ims << "\n";
  }
  std::ofstream pts(fs::path(path) / "points3D.txt");
  pts << "# 3D point list with one line of data per point:\n"
         "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
  pts << std::setprecision(17);
  for (const ModelPoint& p : m.points) {
    pts << p.point3D_id << " " << p.xyz[0] << " " << p.xyz[1] << " " << p.xyz[2] << " " << p.rgb[0] << " " << p.rgb[1]
        << " " << p.rgb[2] << " " << p.error;
    for (const auto& [image_id, k] : p.track) pts << " " << image_id << " " << k;
    pts << "\n";
  }
  if (!cams || !ims || !pts) RGM_USER_ERROR << path << ": cannot write model";
}

namespace {

// A COLMAP binary model file, written value by value.
class BinaryWriter {
 public:
  explicit BinaryWriter(const std::string& path) : path_(path), out_(path, std::ios::binary | std::ios::trunc) {
    if (!out_) RGM_USER_ERROR << path << ": cannot write";
  }
  template <typename T>
  void Put(T v) {
    out_.write(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void Close() {
    out_.close();
    if (!out_) RGM_USER_ERROR << path_ << ": cannot write";
  }

 private:
  std::string path_;
  std::ofstream out_;
};

}  // namespace

void WriteBinaryModel(const Model& m, const std::string& path) {
  ClearModelFolder(path);
  BinaryWriter cams((fs::path(path) / "cameras.bin").string());
  cams.Put<uint64_t>(m.cameras.size());
  for (const auto& [id, c] : m.cameras) {
    cams.Put<int32_t>(static_cast<int32_t>(id));
    cams.Put<int32_t>(c.model_id);
    cams.Put<uint64_t>(static_cast<uint64_t>(c.width));
    cams.Put<uint64_t>(static_cast<uint64_t>(c.height));
    for (double p : c.params) cams.Put<double>(p);
  }
  cams.Close();
  BinaryWriter ims((fs::path(path) / "images.bin").string());
  ims.Put<uint64_t>(m.images.size());
  for (const auto& [id, im] : m.images) {
    ims.Put<uint32_t>(static_cast<uint32_t>(id));
    for (int k = 0; k < 4; ++k) ims.Put<double>(im.qvec[k]);
    for (int k = 0; k < 3; ++k) ims.Put<double>(im.tvec[k]);
    ims.Put<uint32_t>(static_cast<uint32_t>(im.camera_id));
    for (char ch : im.name) ims.Put<char>(ch);
    ims.Put<char>('\0');
    ims.Put<uint64_t>(im.points2D.size());
    for (size_t k = 0; k < im.points2D.size(); ++k) {
      ims.Put<double>(im.points2D[k].x());
      ims.Put<double>(im.points2D[k].y());
      ims.Put<int64_t>(k < im.point3D_ids.size() ? im.point3D_ids[k] : -1);  // colmap's invalid id: all bits set
    }
  }
  ims.Close();
  BinaryWriter pts((fs::path(path) / "points3D.bin").string());
  pts.Put<uint64_t>(m.points.size());
  for (const ModelPoint& p : m.points) {
    pts.Put<uint64_t>(static_cast<uint64_t>(p.point3D_id));
    for (int k = 0; k < 3; ++k) pts.Put<double>(p.xyz[k]);
    for (int k = 0; k < 3; ++k) pts.Put<uint8_t>(static_cast<uint8_t>(p.rgb[k]));
    pts.Put<double>(p.error);
    pts.Put<uint64_t>(p.track.size());
    for (const auto& [image_id, k] : p.track) {
      pts.Put<int32_t>(static_cast<int32_t>(image_id));
      pts.Put<int32_t>(k);
    }
  }
  pts.Close();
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

std::map<int64_t, double> ImageReprojectionErrors(const Model& model) {
  std::map<int64_t, const ModelPoint*> points;
  for (const ModelPoint& p : model.points) points[p.point3D_id] = &p;
  std::map<int64_t, double> errors;
  for (const auto& [id, im] : model.images) {
    const auto cam = model.cameras.find(im.camera_id);
    if (cam == model.cameras.end()) continue;
    const Eigen::Matrix3d R = im.R();
    double sum = 0;
    int n = 0;
    for (size_t k = 0; k < im.point3D_ids.size(); ++k) {
      const auto p = points.find(im.point3D_ids[k]);
      if (p == points.end()) continue;
      const Eigen::Vector3d x = R * p->second->xyz + im.tvec;
      if (x.z() <= 0) continue;
      sum += (cam->second.WorldToImage(Eigen::Vector2d(x.x() / x.z(), x.y() / x.z())) - im.points2D[k]).norm();
      ++n;
    }
    if (n > 0) errors[id] = sum / n;
  }
  return errors;
}

}  // namespace rgm
