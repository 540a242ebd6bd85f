// rgm localize: photographs posed against a workspace's model, the model
// unchanged (hloc's localize_sfm, with rgm's matcher). Each query is matched
// with its most similar model images (retrieval over the matcher's own
// features), the flow looked up at the model images' observed keypoints and
// snapped to the query's own corners, so every match carries a 3D point;
// then the pose by P3P RANSAC and refinement (sfm/absolute_pose.h), the
// camera from EXIF or --ImageReader.*, its focal length estimated where
// neither gives one.
#pragma once

#include <string>
#include <vector>

#include "matcher/anchors.h"
#include "matcher/dense_matcher.h"
#include "matcher/refinement.h"
#include "pipeline/stages.h"
#include "sfm/absolute_pose.h"
#include "sfm/retrieval.h"

namespace rgm {

struct LocalizeOptions {
  std::string workspace_path;     // its sparse/0 (or model_path) and report.json's image_path
  std::string model_path;         // default WS/sparse/0
  std::string model_image_path;   // the model's images; default: report.json's image_path
  std::string image_path;         // the queries
  std::string output_path;        // NAME QW QX QY QZ TX TY TZ per posed query (world to camera)
  std::string report_path;        // default: output_path with .json for its extension
  std::string mask_path;          // the queries' masks (matcher/masks.h)
  ImageReaderOptions reader;      // the queries' cameras
  // Queries of a model camera's size take that camera (the same camera as the
  // model's photographs), instead of EXIF or an estimate.
  bool camera_from_model = false;
  // A query whose focal length was estimated (or read from EXIF) takes a
  // model camera of its size when that camera's focal length is within this
  // share of it and
  // poses it as well (inliers at least 98 %, mean error at most 5 % more): the
  // model's camera, calibrated by many photographs, is the better estimate of
  // the same camera (measured on Herz-Jesus-P25's last third: pair AUC@5 90.0
  // estimated, 91.7 with the model's camera; BENCHMARKS.md). 0: off.
  double adopt_model_camera = 0.03;
  // Model images matched per query, most similar first: num_neighbors, then
  // more, up to max_neighbors, while the query has fewer than
  // enough_correspondences 2D-3D correspondences (measured on Herz-Jesus-P25's
  // last third: 5 gave pair AUC@5 88.4, 10 gave 90.2; BENCHMARKS.md).
  int num_neighbors = 5;
  int max_neighbors = 10;
  int enough_correspondences = 1000;
  // The matches' query ends snapped to the query's own corners (as the match
  // stage snaps), or left where the refinement put them.
  bool snap = true;
  RetrievalOptions retrieval;
  AnchorOptions anchors;
  RefinementOptions refinement;
  AbsolutePoseOptions pose;
  // Each bad value a UserError naming its flag.
  void Check() const;
};

struct QueryPose {
  std::string name;
  AbsolutePose pose;
  bool focal_estimated = false;
  std::vector<std::string> neighbors;  // the model images it was matched with
  int matches = 0;                     // with those images' observed keypoints
  double seconds = 0;
};

struct LocalizeResult {
  std::vector<QueryPose> queries;
  int posed = 0;
  double seconds = 0;
  std::string report_path;
};

LocalizeResult RunLocalize(const LocalizeOptions& options, DenseMatcherInterface& matcher);

// The poses file (hloc's format): "NAME QW QX QY QZ TX TY TZ" per line.
void WritePoses(const std::vector<QueryPose>& queries, const std::string& path);
// Read back: name -> (qvec, tvec). UserError naming the file and line when malformed.
std::vector<ModelImage> ReadPoses(const std::string& path);

}  // namespace rgm
