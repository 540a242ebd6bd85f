// The report page's pictures: previews, thumbnails, match pictures of pairs
// and the view-graph matrix (pipeline/report_page_internal.h).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "pipeline/report_page_internal.h"
#include "util/match_drawing.h"

namespace fs = std::filesystem;

namespace rgm {
namespace report_page_internal {
namespace {

cv::Vec3b Colour(double share, int map) {
  cv::Mat one(1, 1, CV_8UC1, cv::Scalar(static_cast<int>(std::lround(40 + 215 * std::clamp(share, 0.0, 1.0)))));
  cv::Mat out;
  cv::applyColorMap(one, out, map);
  return out.at<cv::Vec3b>(0, 0);
}

// The image at most `side` pixels on its longer side, RGB8, and the scale
// from the database's pixels to it (empty when it cannot be read). JPEG
// decodes at 1/2, 1/4 or 1/8 of the size where that is still at least
// `side` (2-3x faster than decoding all of it); kept for the page's next picture.
cv::Mat Preview(PageData* d, const ImageRow& row, int side, double* scale) {
  const auto key = std::make_pair(row.image.image_id, side);
  const auto kept = d->previews.find(key);
  if (kept != d->previews.end()) {
    *scale = kept->second.second;
    return kept->second.first;
  }
  if (d->options.image_path.empty()) return {};
  const fs::path path = fs::path(d->options.image_path) / row.image.name;
  const auto cam = d->cameras.find(row.image.camera_id);
  if (cam == d->cameras.end()) return {};
  const int64_t longer = std::max(cam->second.width, cam->second.height);
  const int reduce = longer >= 8 * side   ? cv::IMREAD_REDUCED_COLOR_8
                     : longer >= 4 * side ? cv::IMREAD_REDUCED_COLOR_4
                     : longer >= 2 * side ? cv::IMREAD_REDUCED_COLOR_2
                                          : cv::IMREAD_COLOR;
  cv::Mat bgr = cv::imread(path.string(), reduce);
  if (bgr.empty()) return {};
  const double s = std::min(1.0, static_cast<double>(side) / std::max(bgr.cols, bgr.rows));
  cv::Mat small;
  cv::resize(bgr, small, cv::Size(), s, s, cv::INTER_AREA);
  cv::cvtColor(small, small, cv::COLOR_BGR2RGB);
  *scale = static_cast<double>(small.cols) / cam->second.width;
  d->previews[key] = {small, *scale};
  return small;
}

}  // namespace

void WriteThumbnails(PageData* d) {
  for (ImageRow& row : d->rows) {
    double scale = 1;
    cv::Mat rgb = Preview(d, row, d->options.thumbnail_side, &scale).clone();
    if (rgb.empty()) continue;
    cv::cvtColor(rgb, rgb, cv::COLOR_RGB2BGR);
    row.thumbnail = "report_files/thumb_" + std::to_string(row.image.image_id) + ".jpg";
    cv::imwrite((fs::path(d->options.workspace_path) / row.thumbnail).string(), rgb, {cv::IMWRITE_JPEG_QUALITY, 85});
    d->files.push_back(row.thumbnail);
  }
}

// The verified inliers of a pair (or, without a geometry, its raw matches)
// drawn side by side; returns the file relative to WS, "" when an image
// cannot be read.
std::string WritePairPicture(PageData* d, const Database& db, int64_t id1, int64_t id2) {
  const ImageRow& r1 = d->rows[d->row_of.at(id1)];
  const ImageRow& r2 = d->rows[d->row_of.at(id2)];
  const int side = d->options.picture_width / 2;
  double s1 = 1, s2 = 1;
  const cv::Mat a = Preview(d, r1, side, &s1), b = Preview(d, r2, side, &s2);
  if (a.empty() || b.empty()) return "";
  const Keypoints k1 = db.ReadKeypoints(id1), k2 = db.ReadKeypoints(id2);
  const TwoViewGeometry g = db.ReadTwoViewGeometry(id1, id2);
  const bool verified = !g.inlier_matches.empty();
  const FeatureMatches matches = verified ? g.inlier_matches : db.ReadMatches(id1, id2);
  std::vector<Correspondence> lines;
  for (const auto& m : matches) {
    if (m[0] >= k1.size() || m[1] >= k2.size()) continue;
    lines.push_back({static_cast<float>(k1[m[0]][0] * s1), static_cast<float>(k1[m[0]][1] * s1),
                     static_cast<float>(k2[m[1]][0] * s2), static_cast<float>(k2[m[1]][1] * s2),
                     verified ? 1.0f : 0.25f});
  }
  const cv::Mat picture = DrawMatches(a, b, lines, 150);
  const std::string file =
      "report_files/pair_" + std::to_string(id1) + "_" + std::to_string(id2) + ".jpg";
  cv::imwrite((fs::path(d->options.workspace_path) / file).string(), picture, {cv::IMWRITE_JPEG_QUALITY, 85});
  d->files.push_back(file);
  return file;
}


// The view-graph matrix as a PNG; returns its file relative to WS.
std::string WriteViewGraphPicture(PageData* d) {
  const int n = static_cast<int>(d->rows.size());
  const int cell = std::clamp(720 / std::max(n, 1), 3, 24), margin = 28;
  cv::Mat canvas(margin + n * cell + 1, margin + n * cell + 1, CV_8UC3, cv::Scalar(255, 255, 255));
  int64_t most_inliers = 1, most_shared = 1;
  for (const auto& [pair, v] : d->inliers) most_inliers = std::max(most_inliers, v);
  for (const auto& [pair, v] : d->shared_points) most_shared = std::max(most_shared, v);
  const auto fill = [&](int row, int col, const cv::Vec3b& colour) {
    canvas(cv::Rect(margin + col * cell, margin + row * cell, cell, cell)).setTo(cv::Scalar(colour));
  };
  for (const auto& [pair, v] : d->matches) {
    if (!d->row_of.count(pair.first) || !d->row_of.count(pair.second)) continue;
    fill(d->row_of[pair.first], d->row_of[pair.second], cv::Vec3b(200, 200, 200));  // matched, not verified
  }
  for (const auto& [pair, v] : d->inliers) {
    if (!d->row_of.count(pair.first) || !d->row_of.count(pair.second)) continue;
    const double share = std::log1p(static_cast<double>(v)) / std::log1p(static_cast<double>(most_inliers));
    fill(std::min(d->row_of[pair.first], d->row_of[pair.second]),
         std::max(d->row_of[pair.first], d->row_of[pair.second]), Colour(share, cv::COLORMAP_VIRIDIS));
  }
  std::map<int64_t, int> model_row;  // the model's image ids may differ from the database's
  for (const ImageRow& r : d->rows) {
    if (r.registered) model_row[r.model_id] = r.index;
  }
  for (const auto& [pair, v] : d->shared_points) {
    if (!model_row.count(pair.first) || !model_row.count(pair.second)) continue;
    const double share = std::log1p(static_cast<double>(v)) / std::log1p(static_cast<double>(most_shared));
    fill(std::max(model_row[pair.first], model_row[pair.second]),
         std::min(model_row[pair.first], model_row[pair.second]), Colour(share, cv::COLORMAP_INFERNO));
  }
  for (const ImageRow& r : d->rows) {
    fill(r.index, r.index, cv::Vec3b(60, 60, 60));
    if (d->has_model && !r.registered) {  // a red band along its row and column, in the margins
      canvas(cv::Rect(margin - 6, margin + r.index * cell, 5, cell)).setTo(cv::Scalar(0, 0, 220));
      canvas(cv::Rect(margin + r.index * cell, margin - 6, cell, 5)).setTo(cv::Scalar(0, 0, 220));
    }
  }
  const int tick = std::max(1, n / 10);
  for (int i = 0; i < n; i += tick) {
    const std::string label = std::to_string(i);
    cv::putText(canvas, label, cv::Point(1, margin + i * cell + cell / 2 + 4), cv::FONT_HERSHEY_PLAIN, 0.8,
                cv::Scalar(0, 0, 0));
    cv::putText(canvas, label, cv::Point(margin + i * cell, 10), cv::FONT_HERSHEY_PLAIN, 0.8, cv::Scalar(0, 0, 0));
  }
  const std::string file = "report_files/view_graph.png";
  cv::imwrite((fs::path(d->options.workspace_path) / file).string(), canvas);
  d->files.push_back(file);
  return file;
}

}  // namespace report_page_internal
}  // namespace rgm
