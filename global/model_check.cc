#include "global/model_check.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <sstream>

#include "db/database.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/timer.h"

namespace rgm {
namespace {

// The symmetric epipolar distance, in pixels (the mean of each image's
// distance to the other's epipolar line), of keypoints k1 and k2 under the
// posed model's relative pose and cameras.
class ModelEpipolarDistance {
 public:
  ModelEpipolarDistance(const Model& model, const ModelImage& image1, const ModelImage& image2)
      : camera1_(model.cameras.at(image1.camera_id)), camera2_(model.cameras.at(image2.camera_id)) {
    const Eigen::Matrix3d R = image2.R() * image1.R().transpose();
    const Eigen::Vector3d t = image2.tvec - R * image1.tvec;
    Eigen::Matrix3d tx;
    tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
    E_ = tx * R;
  }
  double operator()(const std::array<float, 2>& k1, const std::array<float, 2>& k2) const {
    const Eigen::Vector2d w1 = camera1_.ImageToWorld(Eigen::Vector2d(k1[0], k1[1]));
    const Eigen::Vector2d w2 = camera2_.ImageToWorld(Eigen::Vector2d(k2[0], k2[1]));
    const Eigen::Vector3d x1(w1.x(), w1.y(), 1), x2(w2.x(), w2.y(), 1);
    const Eigen::Vector3d l2 = E_ * x1, l1 = E_.transpose() * x2;
    const double e = std::abs(x2.dot(l2));
    return 0.5 * (camera2_.MeanFocalLength() * e / std::max(1e-12, l2.head<2>().norm()) +
                  camera1_.MeanFocalLength() * e / std::max(1e-12, l1.head<2>().norm()));
  }

 private:
  const Camera& camera1_;
  const Camera& camera2_;
  Eigen::Matrix3d E_;
};

}  // namespace

void ModelCheckOptions::Check() const {
  CheckOption(triangulation_max_error_px >= 0, "PoseGraph.triangulation_max_error_px", triangulation_max_error_px,
              "must not be negative (0: no check against the posed model)");
  CheckOption(pair_check_error_px > 0, "PoseGraph.pair_check_error_px", pair_check_error_px, "must be positive");
  CheckOption(pair_max_off_share > 0 && pair_max_off_share <= 1, "PoseGraph.pair_max_off_share", pair_max_off_share,
              "must be in (0, 1] (1: no pair left out whole)");
}

ModelCheckReport CheckPairsAgainstModel(Database* database, const Model& model, const ModelCheckOptions& o) {
  ModelCheckReport r;
  struct Checked {
    int64_t id1, id2;
    TwoViewGeometry geometry;
    size_t kept = 0;      // inliers within triangulation_max_error_px, at the front of the geometry's
    double off_share = 0;  // of the inliers, those beyond pair_check_error_px
  };
  std::vector<Checked> pairs;
  std::map<int64_t, Keypoints> keypoints;
  const auto keypoints_of = [&](int64_t id) -> const Keypoints& {
    auto it = keypoints.find(id);
    if (it == keypoints.end()) it = keypoints.emplace(id, database->ReadKeypoints(id)).first;
    return it->second;
  };
  for (const auto& [id1, id2] : database->ReadTwoViewGeometryPairs()) {
    const auto i1 = model.images.find(id1), i2 = model.images.find(id2);
    if (i1 == model.images.end() || i2 == model.images.end()) continue;
    Checked c{id1, id2, database->ReadTwoViewGeometry(id1, id2)};
    FeatureMatches& inliers = c.geometry.inlier_matches;
    if (inliers.empty()) continue;
    const ModelEpipolarDistance distance(model, i1->second, i2->second);
    const Keypoints& k1 = keypoints_of(id1);
    const Keypoints& k2 = keypoints_of(id2);
    size_t off = 0;
    for (const auto& m : inliers) {
      // A match naming a keypoint the image lacks is colmap's to refuse, as it would without the check.
      const double d = m[0] < k1.size() && m[1] < k2.size() ? distance(k1[m[0]], k2[m[1]]) : 0.0;
      off += d > o.pair_check_error_px;
      if (d <= o.triangulation_max_error_px) inliers[c.kept++] = m;
    }
    c.off_share = static_cast<double>(off) / static_cast<double>(inliers.size());
    ++r.pairs;
    r.inliers += static_cast<int64_t>(inliers.size());
    pairs.push_back(std::move(c));
  }
  // Whole pairs left out, the most contradicted first, while both images keep
  // another pair of at least kMinKeptInliers inliers (no posed image loses
  // its last link to the points).
  constexpr size_t kMinKeptInliers = 30;
  std::map<int64_t, int> links;
  for (const Checked& c : pairs) {
    if (c.kept >= kMinKeptInliers) ++links[c.id1], ++links[c.id2];
  }
  std::vector<Checked*> order;
  for (Checked& c : pairs) {
    if (c.off_share > o.pair_max_off_share) order.push_back(&c);
  }
  std::sort(order.begin(), order.end(), [](const Checked* a, const Checked* b) { return a->off_share > b->off_share; });
  for (Checked* c : order) {
    const bool link = c->kept >= kMinKeptInliers;
    if (link && (links[c->id1] < 2 || links[c->id2] < 2)) continue;
    if (link) --links[c->id1], --links[c->id2];
    c->kept = 0;
    ++r.pairs_left_out;
    std::ostringstream name;
    name << model.images.at(c->id1).name << " - " << model.images.at(c->id2).name << " ("
         << static_cast<int>(std::lround(100 * c->off_share)) << " %)";
    r.pairs_left_out_names.push_back(name.str());
  }
  DatabaseTransaction transaction(database);
  for (Checked& c : pairs) {
    FeatureMatches& inliers = c.geometry.inlier_matches;
    if (c.kept == inliers.size()) continue;
    r.inliers_left_out += static_cast<int64_t>(inliers.size() - c.kept);
    inliers.resize(c.kept);
    database->WriteTwoViewGeometry(c.id1, c.id2, c.geometry);
  }
  transaction.Commit();
  return r;
}

CheckedDatabase::CheckedDatabase(const std::string& database_path, const std::string& copy_path, const Model& model,
                                 const ModelCheckOptions& o, ModelCheckReport* report)
    : path_(database_path) {
  if (o.triangulation_max_error_px <= 0) return;
  Timer timer;
  copy_ = path_ = copy_path;
  Database(database_path).CopyTo(copy_path);
  Database copy(copy_path);
  *report = CheckPairsAgainstModel(&copy, model, o);
  const ModelCheckReport& c = *report;
  std::ostringstream left_out;
  constexpr size_t kNamed = 5;
  for (size_t k = 0; k < std::min(kNamed, c.pairs_left_out_names.size()); ++k) {
    left_out << (k ? ", " : ": ") << c.pairs_left_out_names[k];
  }
  if (c.pairs_left_out_names.size() > kNamed) left_out << " and " << c.pairs_left_out_names.size() - kNamed << " more";
  LOG_INFO << "checked against the posed model: " << c.inliers_left_out << " of " << c.inliers << " inliers ("
           << c.pairs << " pairs) left out of triangulation: those over " << o.triangulation_max_error_px
           << " px from the model's epipolar lines, and " << c.pairs_left_out << " pairs whole, with over "
           << 100 * o.pair_max_off_share << " % of their inliers beyond " << o.pair_check_error_px << " px"
           << left_out.str() << " (" << timer.ElapsedSeconds() << " s)";
}

CheckedDatabase::~CheckedDatabase() {
  std::error_code ignored;
  if (!copy_.empty()) std::filesystem::remove(copy_, ignored);
}

}  // namespace rgm
