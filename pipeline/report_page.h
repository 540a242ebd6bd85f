// WS/report.html: one self-contained page a photogrammetrist reads after a
// run (or about any workspace, a COLMAP SIFT one too): what registered, what
// did not, and why. Pictures are files in WS/report_files/ (PNG, JPEG) or
// inline SVG; no script, font or style from elsewhere.
//   - summary: registered / all images, points, track length, reprojection
//     error, seconds per stage (from WS/report.json when there is one);
//   - the view graph as an image-by-image matrix: above the diagonal the
//     verified inliers of each pair, below it the 3D points the model's two
//     images share (the pairs the reconstruction stands on); unregistered
//     images marked;
//   - a row per image: registered, keypoints, matched and verified pairs,
//     observations, mean reprojection error, a thumbnail (and, with ground
//     truth, its pose errors);
//   - the weakest links (verified pairs between registered images with the
//     fewest inliers) and each unregistered image's best pairs, each with its
//     match picture;
//   - histograms of track length and reprojection error, the profile, and,
//     with ground truth, the pair-pose recall curve and AUC.
#pragma once

#include <string>
#include <vector>

namespace rgm {

struct ReportPageOptions {
  std::string workspace_path;  // holds sparse/0 (when mapped) and report.json (when rgm wrote it)
  std::string database_path;   // "": WS/database.db
  std::string image_path;      // "": report.json's; without a folder the page has no pictures of images
  std::string gt_path;         // a COLMAP model of the true cameras (optional)
  int weakest_links = 8;       // weakest verified pairs between registered images shown with pictures
  int pairs_per_unregistered = 3;  // best pairs shown for each unregistered image
  int thumbnail_side = 160;    // pixels, the longer side
  int picture_width = 960;     // pixels, a match picture (both images side by side)

  void Check() const;  // each bad value a UserError naming its --Report.* flag
};

struct ReportPage {
  std::string path;                       // WS/report.html
  int images = 0, registered = 0;
  bool has_model = false;                 // WS/sparse/0 was there
  std::vector<std::string> unregistered;  // names, in name order
  std::vector<std::string> files;         // the pictures written, relative to WS
};

// Writes WS/report.html and WS/report_files/ (replacing what an earlier page
// left there); UserError naming the file when the database or a model cannot
// be read.
ReportPage WriteReportPage(const ReportPageOptions& options);

}  // namespace rgm
