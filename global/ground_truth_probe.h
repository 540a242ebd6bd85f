// The global path's steps measured against ground-truth cameras (`rgm
// posegraph --gt_path`): after each step, how wrong its edges or poses are,
// so that one run shows where a reconstruction goes wrong (an outlier edge
// that survived a filter, rotations that are right with positions that are
// not, a round that made things worse). A diagnostic: nothing it measures
// changes what the steps do.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "global/view_graph.h"
#include "sfm/model_io.h"

namespace rgm {

// One step's figures; -1 where the step has no such figure.
struct ProbeRow {
  std::string step;
  int edges = -1;                    // edges of the view graph (edge steps)
  int edges_over_10deg = -1;         // of them, relative rotation or direction over 10 deg off
  int worst_edge_inliers = -1;       // the inliers of the worst of those (-1: none)
  double worst_edge_error_deg = -1;
  double relative_rotation_median_deg = -1, relative_rotation_p90_deg = -1;  // edges, or pairs of posed images
  int images = -1;                   // posed images (pose steps)
  double rotation_median_deg = -1;   // absolute, after aligning to the ground truth
  double centre_median_share = -1;   // centre error as a share of the ground-truth scene's size
  double pair_auc5 = -1;             // pair-pose AUC@5 of every ground-truth pair (missing ones fail)
};

class GroundTruthProbe {
 public:
  // Reads the ground-truth model (UserError naming it when it cannot be read).
  explicit GroundTruthProbe(const std::string& gt_path);
  // The edges' relative poses against the true ones.
  void Edges(const std::string& step, const ViewGraph& graph);
  // Poses (of a model without points, or with): absolute errors and pair AUC.
  void Poses(const std::string& step, const Model& model);
  const std::vector<ProbeRow>& rows() const { return rows_; }

 private:
  Model truth_;
  std::map<std::string, const ModelImage*> by_name_;
  std::vector<ProbeRow> rows_;
};

}  // namespace rgm
