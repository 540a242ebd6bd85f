// The report page's internals (pipeline/report_page.cc, the page and its
// data; pipeline/report_pictures.cc, its pictures): what the page shows, read
// once, and the pictures drawn from it. Not for other callers.
#pragma once

#include <cstdint>
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "db/database.h"
#include "pipeline/report_page.h"
#include "sfm/metrics.h"
#include "sfm/model_io.h"
#include "util/json.h"

namespace rgm {
namespace report_page_internal {

using PairKey = std::pair<int64_t, int64_t>;  // (id1 < id2)

struct ImageRow {
  Image image;
  int index = 0;  // in name order: the view graph's row and column
  int64_t keypoints = 0;
  int matched_pairs = 0, verified_pairs = 0;
  bool registered = false;
  int64_t model_id = -1;  // its id in the model (matched by name)
  int64_t observations = 0;
  double reprojection_error = -1;  // mean over its observations (-1: not registered)
  double rotation_error = -1, centre_error = -1;  // against ground truth (-1: none)
  std::string thumbnail;  // relative to WS, "" when the image could not be read
};

// Everything the page shows, read once.
struct PageData {
  ReportPageOptions options;
  std::vector<ImageRow> rows;           // name order
  std::map<int64_t, int> row_of;        // image_id -> index into rows
  std::map<int64_t, Camera> cameras;    // of the database
  std::map<PairKey, int64_t> matches, inliers, shared_points;
  bool has_model = false;
  Model model;
  ModelSummary summary;
  JsonValue run;  // WS/report.json (null when absent)
  bool has_gt = false;
  Model gt;
  std::vector<std::string> files;
  // Pictures' previews by (image, side), with their scale: an image is in
  // several of the weakest pairs.
  std::map<std::pair<int64_t, int>, std::pair<cv::Mat, double>> previews;
};

// Each image's thumbnail (report_files/thumb_ID.jpg), named in its row.
void WriteThumbnails(PageData* d);
// The verified inliers of a pair (or, without a geometry, its raw matches)
// drawn side by side; returns the file relative to WS, "" when an image
// cannot be read.
std::string WritePairPicture(PageData* d, const Database& db, int64_t id1, int64_t id2);
// The view-graph matrix as a PNG; returns its file relative to WS.
std::string WriteViewGraphPicture(PageData* d);

}  // namespace report_page_internal
}  // namespace rgm
