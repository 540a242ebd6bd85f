#include "tests/support/ground_truth_matcher.h"

#include <Eigen/Geometry>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "util/image_io.h"

namespace fs = std::filesystem;

namespace rgm::testing {

SyntheticDataset RenderDataset(const Scene& scene, const std::vector<PinholeCamera>& cameras,
                               const std::string& image_folder) {
  SyntheticDataset d;
  d.scene = scene;
  d.cameras = cameras;
  fs::create_directories(image_folder);
  for (size_t i = 0; i < cameras.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "view_%02zu.png", i);
    d.names.push_back(name);
    const RenderResult r = Render(scene, cameras[i]);
    cv::Mat bgr;
    cv::cvtColor(r.image, bgr, cv::COLOR_RGB2BGR);
    WriteImage((fs::path(image_folder) / name).string(), bgr);
    d.depths.push_back(r.depth);
    const PinholeCamera& c = cameras[i];
    Camera cam;
    cam.camera_id = static_cast<int64_t>(i) + 1;
    cam.model_id = static_cast<int>(CameraModelId::kPinhole);
    cam.width = c.width;
    cam.height = c.height;
    cam.params = {c.fx, c.fy, c.cx + 0.5, c.cy + 0.5};  // COLMAP pixel convention
    d.ground_truth.cameras[cam.camera_id] = cam;
    ModelImage im;
    im.image_id = static_cast<int64_t>(i) + 1;
    im.camera_id = cam.camera_id;
    im.name = name;
    const Eigen::Quaterniond q(c.R);
    im.qvec = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    im.tvec = c.t;
    d.ground_truth.images[im.image_id] = im;
  }
  return d;
}

int GroundTruthMatcher::IndexOf(const std::string& name) const {
  for (size_t i = 0; i < dataset_->names.size(); ++i) {
    if (dataset_->names[i] == name) return static_cast<int>(i);
  }
  throw std::runtime_error("GroundTruthMatcher: unknown image " + name);
}

DenseMatch GroundTruthMatcher::Match(const ImageView& a, const ImageView& b) {
  const int i = IndexOf(a.name), j = IndexOf(b.name);
  const auto& ci = dataset_->cameras[i];
  const auto& cj = dataset_->cameras[j];
  cv::Mat front_ab, front_ba;
  DenseMatch m;
  m.flow_ab = FlowFromDepth(dataset_->depths[i], ci, cj, &front_ab);
  m.flow_ba = FlowFromDepth(dataset_->depths[j], cj, ci, &front_ba);
  cv::Mat valid_ab = ForwardBackwardValid(m.flow_ab, m.flow_ba) & front_ab;
  cv::Mat valid_ba = ForwardBackwardValid(m.flow_ba, m.flow_ab) & front_ba;
  valid_ab.convertTo(m.certainty_ab, CV_32F);
  valid_ba.convertTo(m.certainty_ba, CV_32F);
  return m;
}

}  // namespace rgm::testing
