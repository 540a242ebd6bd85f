#include "pipeline/report_page.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <map>
#include <set>
#include <sstream>

#include "db/database.h"
#include "pipeline/report_charts.h"
#include "pipeline/report_page_internal.h"
#include "sfm/metrics.h"
#include "sfm/model_io.h"
#include "sfm/pose_eval.h"
#include "util/files.h"
#include "util/json.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

using report_page_internal::ImageRow;
using report_page_internal::PageData;
using report_page_internal::PairKey;
using report_page_internal::WritePairPicture;
using report_page_internal::WriteThumbnails;
using report_page_internal::WriteViewGraphPicture;

PairKey Key(int64_t a, int64_t b) { return {std::min(a, b), std::max(a, b)}; }

// Pairs of registered images and the 3D points both observe.
std::map<PairKey, int64_t> SharedPoints(const Model& model) {
  std::map<int64_t, std::set<int64_t>> seen_by;  // point -> images
  for (const auto& [id, im] : model.images) {
    for (const int64_t p : im.point3D_ids) {
      if (p != -1) seen_by[p].insert(id);
    }
  }
  std::map<PairKey, int64_t> shared;
  for (const auto& entry : seen_by) {
    const std::vector<int64_t> ids(entry.second.begin(), entry.second.end());
    for (size_t a = 0; a < ids.size(); ++a)
      for (size_t b = a + 1; b < ids.size(); ++b) ++shared[{ids[a], ids[b]}];
  }
  return shared;
}

PageData Load(const ReportPageOptions& o) {
  PageData d;
  d.options = o;
  const fs::path ws(o.workspace_path);
  if (d.options.database_path.empty()) d.options.database_path = (ws / "database.db").string();
  RequireDatabase(d.options.database_path);
  const fs::path run_report = ws / "report.json";
  if (fs::exists(run_report)) d.run = ReadJsonFile(run_report.string());
  if (d.options.image_path.empty()) d.options.image_path = d.run.String("image_path");
  const Database db(d.options.database_path);
  for (const Camera& c : db.ReadAllCameras()) d.cameras[c.camera_id] = c;
  std::vector<Image> images = db.ReadAllImages();
  std::sort(images.begin(), images.end(), [](const Image& a, const Image& b) { return a.name < b.name; });
  const std::map<int64_t, int64_t> keypoints = db.ReadKeypointCounts();
  d.matches = db.ReadMatchCounts();
  d.inliers = db.ReadInlierCounts();
  for (const Image& im : images) {
    ImageRow row;
    row.image = im;
    row.index = static_cast<int>(d.rows.size());
    row.keypoints = keypoints.count(im.image_id) ? keypoints.at(im.image_id) : 0;
    d.row_of[im.image_id] = row.index;
    d.rows.push_back(row);
  }
  for (const auto& [pair, n] : d.matches) {
    for (const int64_t id : {pair.first, pair.second}) {
      if (d.row_of.count(id)) ++d.rows[d.row_of[id]].matched_pairs;
    }
  }
  for (const auto& [pair, n] : d.inliers) {
    for (const int64_t id : {pair.first, pair.second}) {
      if (d.row_of.count(id)) ++d.rows[d.row_of[id]].verified_pairs;
    }
  }
  const fs::path model_path = ws / "sparse" / "0";
  d.has_model = fs::is_directory(model_path);
  if (d.has_model) {
    d.model = ReadModel(model_path.string());
    d.summary = Summarise(d.model);
    d.shared_points = SharedPoints(d.model);
    const std::map<int64_t, double> errors = ImageReprojectionErrors(d.model);
    std::map<std::string, int> by_name;
    for (const ImageRow& r : d.rows) by_name[r.image.name] = r.index;
    for (const auto& [id, im] : d.model.images) {
      const auto it = by_name.find(im.name);
      if (it == by_name.end()) continue;
      ImageRow& r = d.rows[it->second];
      r.registered = true;
      r.model_id = id;
      r.observations = im.num_points3D;
      if (errors.count(id)) r.reprojection_error = errors.at(id);
    }
  }
  if (!o.gt_path.empty()) {
    d.gt = ReadModel(o.gt_path);
    d.has_gt = true;
    if (d.has_model) {
      const AbsoluteErrors e = CompareToGroundTruth(d.model, d.gt);
      std::map<std::string, int> by_name;
      for (const ImageRow& r : d.rows) by_name[r.image.name] = r.index;
      for (size_t i = 0; i < e.names.size(); ++i) {
        if (!by_name.count(e.names[i])) continue;
        d.rows[by_name[e.names[i]]].rotation_error = e.rotation_deg[i];
        d.rows[by_name[e.names[i]]].centre_error = e.scene_size > 0 ? e.centre_error[i] / e.scene_size : -1;
      }
    }
  }
  return d;
}

// ---- the page's sections ----

const char* kStyle =
    "body{font-family:sans-serif;margin:24px;color:#222;max-width:1200px}"
    "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px}"
    "th{background:#eee}td.n{text-align:right}tr.bad td{background:#fde2e2}td img{max-height:72px}"
    ".pair{display:inline-block;margin:6px;vertical-align:top}.pair img{max-width:100%}"
    "h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}.note{color:#666;font-size:13px}";

void Summary(const PageData& d, std::ostringstream& h) {
  int registered = 0;
  for (const ImageRow& r : d.rows) registered += r.registered;
  h << "<h2 id=summary>Summary</h2><table>"
    << "<tr><th>registered images</th><td class=n>" << registered << " / " << d.rows.size() << "</td></tr>";
  if (d.has_model) {
    h << "<tr><th>3D points</th><td class=n>" << d.summary.num_points << "</td></tr>"
      << "<tr><th>mean track length</th><td class=n>" << Fixed(d.summary.mean_track_length, 2) << "</td></tr>"
      << "<tr><th>mean reprojection error</th><td class=n>" << Fixed(d.summary.mean_reprojection_error, 3)
      << " px</td></tr>";
  } else {
    h << "<tr><th>model</th><td>none: " << Escape(d.options.workspace_path) << "/sparse/0 does not exist</td></tr>";
  }
  h << "<tr><th>matched / verified pairs</th><td class=n>" << d.matches.size() << " / " << d.inliers.size()
    << "</td></tr></table>";
  const JsonValue* stages = d.run.Find("stage_seconds");
  if (stages && stages->kind == JsonValue::Kind::kObject) {
    h << "<table><tr><th>stage</th><th>seconds</th></tr>";
    std::vector<std::string> order = {"database_creator", "match", "verify", "mapper", "bundle_adjuster"};
    for (const auto& [name, v] : stages->object) {
      if (std::find(order.begin(), order.end(), name) == order.end()) order.push_back(name);
    }
    for (const std::string& name : order) {
      if (stages->object.count(name)) {
        h << "<tr><td>" << Escape(name) << "</td><td class=n>" << Fixed(stages->Number(name), 1) << "</td></tr>";
      }
    }
    if (d.run.Find("total_seconds")) {
      h << "<tr><th>total</th><td class=n>" << Fixed(d.run.Number("total_seconds"), 1) << "</td></tr>";
    }
    h << "</table>";
  }
}

void ImageTable(const PageData& d, std::ostringstream& h) {
  h << "<h2 id=images>Images</h2><table><tr><th>#</th><th></th><th>name</th><th>registered</th><th>keypoints</th>"
    << "<th>matched pairs</th><th>verified pairs</th><th>observations</th><th>mean reprojection error (px)</th>";
  if (d.has_gt) h << "<th>rotation error (deg)</th><th>centre error (share of scene)</th>";
  h << "</tr>";
  for (const ImageRow& r : d.rows) {
    h << "<tr" << (d.has_model && !r.registered ? " class=bad" : "") << "><td class=n>" << r.index << "</td><td>";
    if (!r.thumbnail.empty()) h << "<img src=\"" << r.thumbnail << "\" alt=\"" << Escape(r.image.name) << "\">";
    h << "</td><td>" << Escape(r.image.name) << "</td><td>" << (r.registered ? "yes" : "<b>no</b>")
      << "</td><td class=n>" << r.keypoints << "</td><td class=n>" << r.matched_pairs << "</td><td class=n>"
      << r.verified_pairs << "</td><td class=n>" << r.observations << "</td><td class=n>"
      << (r.reprojection_error >= 0 ? Fixed(r.reprojection_error, 3) : "") << "</td>";
    if (d.has_gt) {
      h << "<td class=n>" << (r.rotation_error >= 0 ? Fixed(r.rotation_error, 2) : "") << "</td><td class=n>"
        << (r.centre_error >= 0 ? Fixed(r.centre_error, 4) : "") << "</td>";
    }
    h << "</tr>";
  }
  h << "</table>";
}

void PairFigure(PageData* d, const Database& db, const PairKey& pair, std::ostringstream& h) {
  const ImageRow& a = d->rows[d->row_of.at(pair.first)];
  const ImageRow& b = d->rows[d->row_of.at(pair.second)];
  const int64_t inl = d->inliers.count(pair) ? d->inliers.at(pair) : 0;
  const int64_t raw = d->matches.count(pair) ? d->matches.at(pair) : 0;
  h << "<div class=pair><div>" << Escape(a.image.name) << " (#" << a.index << ") - " << Escape(b.image.name)
    << " (#" << b.index << "): " << inl << " verified of " << raw << " matches";
  if (a.registered && b.registered) {
    const auto shared = d->shared_points.find(Key(a.model_id, b.model_id));
    h << ", " << (shared == d->shared_points.end() ? 0 : shared->second) << " shared 3D points";
  }
  h << "</div>";
  const std::string file = WritePairPicture(d, db, pair.first, pair.second);
  if (!file.empty()) h << "<img src=\"" << file << "\" alt=\"matches\">";
  h << "</div>";
}

void WeakLinks(PageData* d, std::ostringstream& h) {
  const Database db(d->options.database_path);
  std::vector<std::pair<int64_t, PairKey>> weak;
  for (const auto& [pair, v] : d->inliers) {
    if (!d->row_of.count(pair.first) || !d->row_of.count(pair.second)) continue;
    if (d->rows[d->row_of[pair.first]].registered && d->rows[d->row_of[pair.second]].registered) {
      weak.push_back({v, pair});
    }
  }
  std::sort(weak.begin(), weak.end());
  if (weak.size() > static_cast<size_t>(d->options.weakest_links)) weak.resize(d->options.weakest_links);
  h << "<h2 id=weakest>Weakest links</h2><p class=note>Verified pairs between registered images with the fewest inliers"
    << " (green lines: the inliers).</p>";
  if (weak.empty()) h << "<p>none</p>";
  for (const auto& w : weak) PairFigure(d, db, w.second, h);

  h << "<h2 id=unregistered>Images that did not register</h2>";
  bool any = false;
  for (const ImageRow& r : d->rows) {
    if (!d->has_model || r.registered) continue;
    any = true;
    std::vector<std::pair<int64_t, PairKey>> best;  // by verified inliers, then raw matches
    for (const auto& [pair, v] : d->matches) {
      if (pair.first != r.image.image_id && pair.second != r.image.image_id) continue;
      const int64_t inl = d->inliers.count(pair) ? d->inliers.at(pair) : 0;
      best.push_back({-(inl * 1000000 + v), pair});
    }
    std::sort(best.begin(), best.end());
    h << "<h3>" << Escape(r.image.name) << " (#" << r.index << "): " << r.matched_pairs << " matched, "
      << r.verified_pairs << " verified pairs</h3>";
    if (best.empty()) h << "<p>no pair has a match</p>";
    for (size_t k = 0; k < best.size() && k < static_cast<size_t>(d->options.pairs_per_unregistered); ++k) {
      PairFigure(d, db, best[k].second, h);
    }
  }
  if (!d->has_model) h << "<p>no model to compare with</p>";
  else if (!any) h << "<p>none: every image registered</p>";
}

void Distributions(const PageData& d, std::ostringstream& h) {
  if (!d.has_model || d.model.points.empty()) return;
  std::vector<double> tracks, errors;
  double longest = 2;
  for (const ModelPoint& p : d.model.points) {
    tracks.push_back(static_cast<double>(p.track_length));
    errors.push_back(p.error);
    longest = std::max(longest, static_cast<double>(p.track_length));
  }
  const double track_hi = std::min(longest, 30.0) + 1;
  h << "<h2 id=distributions>Tracks and errors</h2><div class=pair>"
    << SvgHistogram(tracks, 2, track_hi, static_cast<int>(track_hi - 2), "track length (images per point)")
    << "</div><div class=pair>" << SvgHistogram(errors, 0, 2.0, 40, "reprojection error of points (px)") << "</div>";
}

void GroundTruth(const PageData& d, std::ostringstream& h) {
  if (!d.has_gt) return;
  const Database db(d.options.database_path);
  std::vector<std::pair<std::string, std::vector<double>>> series;
  const std::vector<double> from_db = Errors(EvaluateDatabasePoses(db, d.gt, DatabasePoseEvalOptions()));
  series.push_back({"database pairs (E from the verified matches)", from_db});
  if (d.has_model) series.push_back({"the model's poses", Errors(PairwisePoseErrors(d.model, d.gt))});
  h << "<h2 id=ground-truth>Against ground truth</h2><table><tr><th></th><th>AUC@5</th><th>AUC@10</th><th>AUC@20</th></tr>";
  for (const auto& [label, errors] : series) {
    const std::vector<double> auc = PoseAuc(errors, {5, 10, 20});
    h << "<tr><td>" << Escape(label) << "</td><td class=n>" << Fixed(auc[0], 1) << "</td><td class=n>"
      << Fixed(auc[1], 1) << "</td><td class=n>" << Fixed(auc[2], 1) << "</td></tr>";
  }
  h << "</table><p class=note>Recall of relative-pose errors over every pair of the ground truth's images"
    << " (max of rotation and translation-direction angle; a pair without a pose counts as a miss).</p>"
    << SvgRecall(series);
}

void ProfileTable(const PageData& d, std::ostringstream& h) {
  const JsonValue* profile = d.run.Find("profile");
  if (!profile || profile->kind != JsonValue::Kind::kObject) return;
  const double total = d.run.Number("total_seconds", 0);
  h << "<h2 id=profile>Where the time went</h2><table><tr><th>section</th><th>calls</th><th>seconds</th><th>share</th></tr>";
  for (const auto& [name, entry] : profile->object) {
    const size_t depth = static_cast<size_t>(std::count(name.begin(), name.end(), '/'));
    const std::string leaf = name.substr(name.rfind('/') == std::string::npos ? 0 : name.rfind('/') + 1);
    const double seconds = entry.Number("seconds");
    h << "<tr><td style=\"padding-left:" << 8 + 18 * depth << "px\">" << Escape(leaf) << "</td><td class=n>"
      << static_cast<int64_t>(entry.Number("calls")) << "</td><td class=n>" << Fixed(seconds, 2) << "</td><td class=n>"
      << (total > 0 ? Fixed(100 * seconds / total, 1) + " %" : "") << "</td></tr>";
  }
  h << "</table>";
}

}  // namespace

void ReportPageOptions::Check() const {
  CheckOption(weakest_links >= 0, "Report.weakest_links", weakest_links, "must not be negative");
  CheckOption(pairs_per_unregistered >= 0, "Report.pairs_per_unregistered", pairs_per_unregistered,
              "must not be negative");
  CheckOption(thumbnail_side >= 16, "Report.thumbnail_side", thumbnail_side, "must be at least 16");
  CheckOption(picture_width >= 64, "Report.picture_width", picture_width, "must be at least 64");
}

ReportPage WriteReportPage(const ReportPageOptions& options) {
  options.Check();
  Timer timer;
  PageData d = Load(options);
  const fs::path folder = fs::path(d.options.workspace_path) / "report_files";
  std::error_code ec;
  fs::remove_all(folder, ec);
  fs::create_directories(folder);
  WriteThumbnails(&d);
  std::ostringstream h;
  h << "<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>rgm report: "
    << Escape(fs::path(d.options.workspace_path).filename().string()) << "</title><style>" << kStyle
    << "</style></head><body><h1>Reconstruction report</h1><p class=note>workspace "
    << Escape(d.options.workspace_path) << "<br>database " << Escape(d.options.database_path);
  if (!d.options.image_path.empty()) h << "<br>images " << Escape(d.options.image_path);
  h << "</p><p><a href=#summary>summary</a> · <a href=#view-graph>view graph</a> · <a href=#images>images</a> · "
    << "<a href=#weakest>weakest links</a> · <a href=#unregistered>not registered</a> · "
    << "<a href=#distributions>tracks and errors</a> · " << (d.has_gt ? "<a href=#ground-truth>ground truth</a> · " : "")
    << "<a href=#profile>time</a></p>";
  Summary(d, h);
  const std::string graph = WriteViewGraphPicture(&d);
  h << "<h2 id=view-graph>View graph</h2><p class=note>Row and column <i>i</i> are image #<i>i</i> of the table below. Above"
    << " the diagonal: verified inliers of the pair (viridis, log scale; grey: matched but not verified). Below:"
    << " 3D points the model's two images share (inferno, log scale). Red marks: images that did not"
    << " register.</p><img src=\"" << graph << "\" alt=\"view graph\">";
  ImageTable(d, h);
  WeakLinks(&d, h);
  Distributions(d, h);
  GroundTruth(d, h);
  ProfileTable(d, h);
  h << "<p class=note>written by rgm report in " << Fixed(timer.ElapsedSeconds(), 1) << " s</p></body></html>\n";

  ReportPage page;
  page.path = (fs::path(d.options.workspace_path) / "report.html").string();
  WriteFileAtomically(page.path, h.str());
  page.images = static_cast<int>(d.rows.size());
  page.has_model = d.has_model;
  for (const ImageRow& r : d.rows) {
    page.registered += r.registered;
    if (d.has_model && !r.registered) page.unregistered.push_back(r.image.name);
  }
  page.files = d.files;
  return page;
}

}  // namespace rgm
