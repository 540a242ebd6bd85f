#include "global/ground_truth_probe.h"

#include <algorithm>
#include <cstdio>

#include "sfm/metrics.h"
#include "util/logging.h"

namespace rgm {
namespace {

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return -1;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

}  // namespace

GroundTruthProbe::GroundTruthProbe(const std::string& gt_path) : truth_(ReadModel(gt_path)) {
  for (const auto& [id, im] : truth_.images) by_name_[im.name] = &im;
}

void GroundTruthProbe::Edges(const std::string& step, const ViewGraph& graph) {
  ProbeRow row;
  row.step = step;
  row.edges = 0;
  row.edges_over_10deg = 0;
  std::vector<double> rotation;
  for (const ViewGraphEdge& e : graph.edges) {
    const auto a = by_name_.find(graph.images.at(e.image_id1).name);
    const auto b = by_name_.find(graph.images.at(e.image_id2).name);
    if (a == by_name_.end() || b == by_name_.end()) continue;
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    RelativePose(*a->second, *b->second, &R, &t);
    double r = 0, d = 0;
    RelativePoseError(e.R, e.t, R, t, &r, &d);
    if (!e.HasTranslation()) d = 0;  // a pure rotation: only its rotation can be judged
    ++row.edges;
    rotation.push_back(r);
    const double error = std::max(r, d);
    if (error > 10) {
      ++row.edges_over_10deg;
      if (e.num_inliers > row.worst_edge_inliers) row.worst_edge_inliers = e.num_inliers, row.worst_edge_error_deg = error;
    }
  }
  row.relative_rotation_median_deg = rotation.empty() ? -1 : Median(rotation);
  row.relative_rotation_p90_deg = Percentile(rotation, 0.9);
  char line[320];
  std::snprintf(line, sizeof(line),
                "ground truth | %s: %d edges, relative rotation median %.2f deg, p90 %.2f deg; %d edges over 10 deg off%s",
                step.c_str(), row.edges, row.relative_rotation_median_deg, row.relative_rotation_p90_deg,
                row.edges_over_10deg,
                row.worst_edge_inliers < 0 ? ""
                                           : (" (worst with most inliers: " + std::to_string(row.worst_edge_inliers) +
                                              " inliers, " + std::to_string(static_cast<int>(row.worst_edge_error_deg)) +
                                              " deg)").c_str());
  LOG_INFO << line;
  rows_.push_back(row);
}

void GroundTruthProbe::Poses(const std::string& step, const Model& model) {
  ProbeRow row;
  row.step = step;
  const AbsoluteErrors abs = CompareToGroundTruth(model, truth_);
  row.images = abs.registered;
  if (!abs.rotation_deg.empty()) row.rotation_median_deg = Median(abs.rotation_deg);
  if (!abs.centre_error.empty() && abs.scene_size > 0) row.centre_median_share = Median(abs.centre_error) / abs.scene_size;
  const std::vector<PairPoseError> pairs = PairwisePoseErrors(model, truth_);
  std::vector<double> relative;
  for (const PairPoseError& p : pairs) {
    if (std::isfinite(p.rotation_deg)) relative.push_back(p.rotation_deg);
  }
  row.relative_rotation_median_deg = relative.empty() ? -1 : Median(relative);
  row.relative_rotation_p90_deg = Percentile(relative, 0.9);
  row.pair_auc5 = PoseAuc(Errors(pairs), {5.0})[0];
  char line[320];
  std::snprintf(line, sizeof(line),
                "ground truth | %s: %d of %zu images; rotation median %.2f deg (pairs: median %.2f, p90 %.2f); centre "
                "median %.2f %% of the scene; pair AUC@5 %.1f",
                step.c_str(), row.images, truth_.images.size(), row.rotation_median_deg,
                row.relative_rotation_median_deg, row.relative_rotation_p90_deg, 100 * row.centre_median_share,
                row.pair_auc5);
  LOG_INFO << line;
  rows_.push_back(row);
}

}  // namespace rgm
