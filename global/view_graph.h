// The view graph of a COLMAP database: images as nodes, verified two-view
// geometries as edges carrying the relative pose cam2_from_cam1 and the
// inlier count. Building it, self-calibrating a focal length that has no
// prior, and cleaning it: triangle rotation cycles and connected components.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "db/database.h"
#include "global/view_graph_calibration.h"

namespace rgm {

struct ViewGraphEdge {
  int64_t image_id1 = -1, image_id2 = -1;  // image_id1 < image_id2
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // cam2_from_cam1
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // unit direction of cam2_from_cam1; zero when unknown
  int num_inliers = 0;                              // verified inlier matches
  int config = kUndefined;                          // TwoViewConfig of the geometry
  FeatureMatches inliers;                           // the verified inlier matches (keypoint indices)
  bool HasTranslation() const { return t.squaredNorm() > 0.5; }
};

struct ViewGraph {
  std::map<int64_t, Image> images;    // image_id -> image
  std::map<int64_t, Camera> cameras;  // the intrinsics the edges were computed with
  std::vector<ViewGraphEdge> edges;
  std::map<int64_t, Keypoints> keypoints;  // of every image with an edge, as read once from the database
  // Cameras without a prior focal length that look alike (the same model,
  // size and database intrinsics: COLMAP's camera per image of one body
  // without EXIF): camera -> the group's first camera. Calibrated from one
  // start, and adjusted as one by the global path's bundle adjustments.
  std::map<int64_t, int64_t> alike_cameras;
};

// The camera that stands for `camera_id` in `alike` (a ViewGraph's
// alike_cameras): its group's first, or itself.
inline int64_t AlikeCameraOf(const std::map<int64_t, int64_t>& alike, int64_t camera_id) {
  const auto it = alike.find(camera_id);
  return it == alike.end() ? camera_id : it->second;
}

struct ViewGraphOptions {
  int min_num_inliers = 30;            // edges with fewer verified inliers are not used
  bool self_calibrate = true;          // estimate f of cameras without a prior focal length from the F matrices
  bool refine_calibration = true;      // then refine them jointly from the inliers (view_graph_calibration.h)
  bool share_alike_cameras = true;     // ViewGraph::alike_cameras: calibrated and adjusted as one
  ViewGraphCalibrationOptions calibration;
  double max_cycle_error_deg = 5.0;    // a triangle whose rotations compose to more than this is inconsistent
  bool reestimate_essential = true;    // E again from the inliers (5-point, LO-RANSAC) with the final intrinsics
  double essential_max_error = 1.0;    // its threshold, pixels
  void Check() const;  // --PoseGraph.min_num_inliers, --PoseGraph.max_cycle_error_deg named
};

struct ViewGraphReport {
  int pairs_read = 0;          // two-view geometries with inliers
  int edges_few_inliers = 0;   // below min_num_inliers
  int edges_no_pose = 0;       // degenerate, watermark, or no pose by cheirality
  int edges_calibration = 0;   // inliers disagree with the calibrated cameras
  int edges_cycles = 0;        // dropped by the triangle check
  int images_outside = 0;      // images not in the largest connected component
  std::map<int64_t, std::pair<double, double>> self_calibrated;  // camera_id -> (database f, new f)
  ViewGraphCalibrationReport calibration;                        // when refined
};

// Reads the graph: every two-view geometry with inliers, the focal lengths
// of cameras without a prior calibrated from them (a robust F-based start,
// then the joint refinement of view_graph_calibration.h, which also drops
// the pairs that disagree), and each pair's relative pose recomputed with
// those cameras: by default E again
// from the inliers (more accurate than E = K^T F K from a 4 px F), else, or
// when that fails, from the stored E, F or H.
ViewGraph ReadViewGraph(const Database& database, const ViewGraphOptions& options, ViewGraphReport* report);

// Focal length (principal point fixed) that makes K^T F K most like an
// essential matrix (equal non-zero singular values) over the given F's.
// Returns 0 when fewer than 3 F's are given.
double SelfCalibrateFocal(const std::vector<Eigen::Matrix3d>& fundamentals, const std::vector<double>& weights,
                          double cx, double cy, double min_focal, double max_focal);

// Keeps, in order, the edges k for which keep(k) holds, moving rather than
// copying them (each carries its inlier matches); returns how many were dropped.
int KeepEdges(std::vector<ViewGraphEdge>* edges, const std::function<bool(size_t k)>& keep);

// Drops edges that are inconsistent in most of their rotation triangles, one
// at a time, the most contradicted first (then the one with fewer inliers),
// each counting only the triangles whose edges are all still in; returns how
// many were dropped. Edges in no triangle are kept. The dropped edges are
// moved into `dropped` when it is given.
int FilterByTriangles(ViewGraph* graph, double max_cycle_error_deg, std::vector<ViewGraphEdge>* dropped = nullptr);

// Keeps the largest connected component (over edges with a translation when
// `translation_only`); returns the number of images removed.
int KeepLargestComponent(ViewGraph* graph, bool translation_only);

}  // namespace rgm
