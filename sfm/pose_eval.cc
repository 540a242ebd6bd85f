#include "sfm/pose_eval.h"

#include "sfm/relative_pose.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/progress.h"

namespace rgm {

void DatabasePoseEvalOptions::Check() const {
  CheckOption(ransac_threshold > 0, "ransac_threshold", ransac_threshold, "must be positive");
  RGM_CHECK(confidence > 0 && confidence < 1 && min_num_matches >= 5) << "pose evaluation: confidence, min_num_matches";
}

std::vector<PairPoseError> EvaluateDatabasePoses(const Database& db, const Model& gt,
                                                 const DatabasePoseEvalOptions& o) {
  o.Check();
  std::map<std::string, Image> db_images;
  for (const Image& im : db.ReadAllImages()) db_images[im.name] = im;
  std::map<int64_t, Camera> db_cameras;
  for (const Camera& c : db.ReadAllCameras()) db_cameras[c.camera_id] = c;

  std::vector<const ModelImage*> images;
  for (const auto& [id, im] : gt.images) images.push_back(&im);
  std::map<int64_t, Keypoints> keypoints;  // ground-truth pixel units
  auto kp = [&](const Image& im, const Camera& true_camera) -> const Keypoints& {
    auto it = keypoints.find(im.image_id);
    if (it != keypoints.end()) return it->second;
    Keypoints k = db.ReadKeypoints(im.image_id);
    const Camera& c = db_cameras.at(im.camera_id);
    const double sx = c.width > 0 ? static_cast<double>(true_camera.width) / c.width : 1.0;
    const double sy = c.height > 0 ? static_cast<double>(true_camera.height) / c.height : 1.0;
    for (auto& p : k) p = {static_cast<float>(p[0] * sx), static_cast<float>(p[1] * sy)};
    return keypoints.emplace(im.image_id, std::move(k)).first->second;
  };

  std::vector<PairPoseError> out;
  const int total = static_cast<int>(images.size() * (images.size() - 1) / 2);
  ProgressBar bar("pose evaluation", total, "pairs");
  for (size_t i = 0; i < images.size(); ++i) {
    for (size_t j = i + 1; j < images.size(); ++j) {
      bar.Advance();
      PairPoseError pe;
      pe.name1 = images[i]->name;
      pe.name2 = images[j]->name;
      auto a = db_images.find(pe.name1), b = db_images.find(pe.name2);
      if (a == db_images.end() || b == db_images.end()) {
        out.push_back(pe);
        continue;
      }
      const Camera& c1 = gt.cameras.at(images[i]->camera_id);
      const Camera& c2 = gt.cameras.at(images[j]->camera_id);
      FeatureMatches matches;
      if (o.verified) {
        if (db.ExistsTwoViewGeometry(a->second.image_id, b->second.image_id)) {
          matches = db.ReadTwoViewGeometry(a->second.image_id, b->second.image_id).inlier_matches;
        }
      } else if (db.ExistsMatches(a->second.image_id, b->second.image_id)) {
        matches = db.ReadMatches(a->second.image_id, b->second.image_id);
      }
      pe.num_matches = static_cast<int>(matches.size());
      if (pe.num_matches >= o.min_num_matches) {
        std::vector<Eigen::Vector2d> x1, x2;
        NormalisedInliers(c1, kp(a->second, c1), c2, kp(b->second, c2), matches, &x1, &x2);
        const double threshold = o.ransac_threshold / (0.5 * (c1.MeanFocalLength() + c2.MeanFocalLength()));
        const RelativePoseResult pose = EstimateRelativePose(x1, x2, threshold, o.confidence);
        if (pose.success) {
          Eigen::Matrix3d R_gt;
          Eigen::Vector3d t_gt;
          RelativePose(*images[i], *images[j], &R_gt, &t_gt);
          pe.rotation_deg = RotationAngleDeg(pose.R * R_gt.transpose());
          const double t = AngleBetweenDeg(pose.t, t_gt);
          pe.translation_deg = std::min(t, 180.0 - t);
        }
      }
      out.push_back(pe);
    }
  }
  bar.Finish();
  return out;
}

}  // namespace rgm
