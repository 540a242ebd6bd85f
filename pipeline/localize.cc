#include "pipeline/localize.h"

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <sstream>
#include <unordered_map>

#include "db/exif.h"
#include "matcher/masks.h"
#include "pipeline/match_setup.h"
#include "sfm/model_io.h"
#include "util/files.h"
#include "util/image_io.h"
#include "util/json.h"
#include "util/logging.h"
#include "util/lru_cache.h"
#include "util/profile.h"
#include "util/progress.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

// A model image as the queries use it: its observed keypoints (those with a
// 3D point) as anchors, and each one's point.
struct ModelView {
  const ModelImage* image = nullptr;
  AnchorPoints anchors;
  std::unordered_map<uint64_t, int64_t> point_of;  // ExactPointKey -> point3D id
};

// The camera of a query of `size`; *known: its focal length is given (the
// user's parameters, a model camera, EXIF), not to be estimated.
Camera QueryCamera(const std::string& path, const cv::Size& size, const LocalizeOptions& o, const Model& model,
                   bool* known, std::string* source) {
  const int model_id = static_cast<int>(CameraModelByName(o.reader.camera_model).id);
  *known = true;
  if (!o.reader.camera_params.empty()) {
    Camera c = MakeCamera(model_id, size.width, size.height, 1.0);
    c.params = ParseCameraParams(o.reader.camera_params, model_id);
    *source = "given";
    return c;
  }
  if (o.camera_from_model) {
    for (const auto& [id, c] : model.cameras) {
      if (c.width == size.width && c.height == size.height) {
        *source = "model camera " + std::to_string(id);
        return c;
      }
    }
  }
  if (const auto exif = ReadExifFocalLengthPixels(path, size.width, size.height)) {
    *source = "EXIF";
    return MakeCamera(model_id, size.width, size.height, *exif);
  }
  *known = false;
  *source = "estimated";
  return MakeCamera(model_id, size.width, size.height,
                    o.reader.default_focal_length_factor * std::max(size.width, size.height));
}

std::string DefaultReportPath(const std::string& output_path) {
  fs::path p(output_path);
  const std::string report = p.replace_extension(".json").string();
  return report == output_path ? output_path + ".report.json" : report;
}

// The model's image folder as the workspace's report.json records it.
std::string ModelImagePath(const std::string& workspace_path) {
  const std::string report = (fs::path(workspace_path) / "report.json").string();
  std::error_code ec;
  if (!fs::is_regular_file(report, ec)) {
    RGM_USER_ERROR << report << ": no report of the reconstruction, which names its image folder: pass "
                   << "--model_image_path";
  }
  std::ifstream in(report);
  std::stringstream text;
  text << in.rdbuf();
  const std::string path = ParseJson(text.str(), report).String("image_path");
  if (path.empty()) RGM_USER_ERROR << report << ": names no image_path: pass --model_image_path";
  return path;
}

}  // namespace

void LocalizeOptions::Check() const {
  reader.Check();
  retrieval.Check();
  anchors.Check();
  refinement.Check();
  pose.Check();
  CheckOption(num_neighbors >= 1, "Localize.num_neighbors", num_neighbors, "must be at least 1");
  CheckOption(max_neighbors >= num_neighbors, "Localize.max_neighbors", max_neighbors,
              "must be at least --Localize.num_neighbors");
  CheckOption(enough_correspondences >= 0, "Localize.enough_correspondences", enough_correspondences,
              "must not be negative");
  std::error_code ec;
  CheckOption(mask_path.empty() || fs::is_directory(mask_path, ec), "ImageReader.mask_path", mask_path,
              "must be a folder of masks (NAME.png for image NAME)");
  if (output_path.empty()) RGM_USER_ERROR << "missing --output_path";
  if (workspace_path.empty() && model_path.empty()) RGM_USER_ERROR << "missing --workspace_path";
  // The folders, before the network loads.
  const std::string model = model_path.empty() ? (fs::path(workspace_path) / "sparse" / "0").string() : model_path;
  if (!fs::is_directory(model, ec)) RGM_USER_ERROR << model << ": model folder does not exist";
  if (!fs::is_directory(image_path, ec)) RGM_USER_ERROR << image_path << ": query folder does not exist";
}

LocalizeResult RunLocalize(const LocalizeOptions& given, DenseMatcherInterface& matcher) {
  given.Check();
  LocalizeOptions o = given;
  Timer total;
  if (o.model_path.empty()) o.model_path = (fs::path(o.workspace_path) / "sparse" / "0").string();
  std::error_code ec;
  if (!fs::is_directory(o.model_path, ec)) RGM_USER_ERROR << o.model_path << ": model folder does not exist";
  if (o.model_image_path.empty()) o.model_image_path = ModelImagePath(o.workspace_path);
  if (o.report_path.empty()) o.report_path = DefaultReportPath(o.output_path);
  if (o.anchors.min_certainty < 0) o.anchors.min_certainty = matcher.CertaintyThreshold();
  if (!fs::is_directory(o.model_image_path, ec)) {
    RGM_USER_ERROR << o.model_image_path << ": the model's image folder does not exist (--model_image_path)";
  }
  {
    const fs::path parent = fs::path(o.output_path).parent_path();
    if (!parent.empty()) fs::create_directories(parent, ec);
    if (ec) RGM_USER_ERROR << o.output_path << ": cannot create its folder (" << ec.message() << ")";
  }
  const Model model = ReadModel(o.model_path);
  if (model.images.size() < 2) RGM_USER_ERROR << o.model_path << ": the model has fewer than 2 registered images";
  std::unordered_map<int64_t, Eigen::Vector3d> xyz;
  for (const ModelPoint& p : model.points) xyz[p.point3D_id] = p.xyz;
  std::vector<ModelView> views;
  for (const auto& [id, image] : model.images) {
    ModelView v;
    v.image = &image;
    for (size_t k = 0; k < image.points2D.size(); ++k) {
      if (k >= image.point3D_ids.size() || image.point3D_ids[k] < 0 || !xyz.count(image.point3D_ids[k])) continue;
      const std::array<float, 2> a = {static_cast<float>(image.points2D[k].x()), static_cast<float>(image.points2D[k].y())};
      v.anchors.push_back(a);
      v.point_of[ExactPointKey(a[0], a[1])] = image.point3D_ids[k];
    }
    views.push_back(std::move(v));
  }

  // Every query checked before any matching: readable, large enough, its mask there and of its size.
  const std::vector<std::string> names = ListImages(o.image_path);
  std::vector<cv::Size> sizes;
  for (const std::string& name : names) {
    const std::string path = (fs::path(o.image_path) / name).string();
    sizes.push_back(ReadImageSize(path));
    RequireMatchableSize(path, sizes.back());
    if (!o.mask_path.empty()) ReadMask(o.mask_path, name, sizes.back());
  }
  for (const ModelView& v : views) {
    const std::string path = (fs::path(o.model_image_path) / v.image->name).string();
    if (!fs::exists(path, ec)) {
      RGM_USER_ERROR << path << ": an image of the model " << o.model_path << " is not in --model_image_path "
                     << o.model_image_path;
    }
  }
  LOG_INFO << names.size() << " queries against " << model.images.size() << " model images and "
           << model.points.size() << " points (" << o.model_path << ")";

  LruCache<int, cv::Mat> decoded(256ll << 20, [](const cv::Mat& m) { return static_cast<int64_t>(m.total() * m.elemSize()); });
  const auto model_pixels = [&](int v) {
    return *decoded.Get(v, [&] { return ReadImage((fs::path(o.model_image_path) / views[v].image->name).string()); });
  };
  RefinementImageCache prepared(o.refinement.levels, static_cast<int64_t>(o.refinement.image_cache_mb) << 20);
  matcher.SetFullResolution(false);

  // Retrieval: the queries' and the model images' descriptors together.
  const int m = static_cast<int>(views.size());
  std::vector<std::vector<int>> neighbors(names.size());
  if (m <= o.max_neighbors) {
    for (auto& n : neighbors) {
      for (int v = 0; v < m; ++v) n.push_back(v);
    }
  } else {
    ProfileScope scope("localize/retrieval");
    ProgressBar bar("retrieval features", m + static_cast<int64_t>(names.size()), "images");
    std::vector<cv::Mat> local;
    for (int v = 0; v < m; ++v) {
      local.push_back(matcher.LocalFeatures({views[v].image->name, model_pixels(v)}));
      bar.Advance(1, views[v].image->name);
    }
    for (const std::string& name : names) {
      local.push_back(matcher.LocalFeatures({"query:" + name, ReadImage((fs::path(o.image_path) / name).string())}));
      bar.Advance(1, name);
    }
    bar.Finish();
    const cv::Mat d = GlobalDescriptors(local, o.retrieval);
    for (size_t q = 0; q < names.size(); ++q) {
      std::vector<std::pair<double, int>> scored;
      for (int v = 0; v < m; ++v) scored.emplace_back(-d.row(m + static_cast<int>(q)).dot(d.row(v)), v);
      std::sort(scored.begin(), scored.end());
      for (int k = 0; k < o.max_neighbors; ++k) neighbors[q].push_back(scored[k].second);
    }
  }

  LocalizeResult result;
  ProgressBar bar("localizing", static_cast<int64_t>(names.size()), "queries");
  for (size_t q = 0; q < names.size(); ++q) {
    ProfileScope scope("localize/queries");
    Timer timer;
    QueryPose out;
    out.name = names[q];
    const std::string path = (fs::path(o.image_path) / names[q]).string();
    const cv::Mat pixels = ReadImage(path);
    const RefinementImage grey_q(pixels, o.refinement.levels);
    const cv::Mat mask_q = o.mask_path.empty() ? cv::Mat() : ReadMask(o.mask_path, names[q], pixels.size());
    AnchorOptions anchor_options = o.anchors;
    AnchorPoints anchors_q;
    if (o.snap) {
      anchors_q = KeepUnmasked(DetectAnchors(grey_q, o.anchors), mask_q);
    } else {
      anchor_options.keep_unsnapped = true;  // the refined ends, no corners to snap to
    }
    bool known = false;
    std::string source;
    const Camera camera = QueryCamera(path, pixels.size(), o, model, &known, &source);
    out.focal_estimated = !known;
    // 2D-3D correspondences, each (query corner, point) once.
    std::map<std::pair<uint64_t, int64_t>, size_t> seen;
    std::vector<Eigen::Vector2d> points2D;
    std::vector<Eigen::Vector3d> points3D;
    for (int v : neighbors[q]) {
      if (static_cast<int>(out.neighbors.size()) >= o.num_neighbors &&
          static_cast<int>(points2D.size()) >= o.enough_correspondences) {
        break;
      }
      const ModelView& view = views[v];
      out.neighbors.push_back(view.image->name);
      const cv::Mat model_image = model_pixels(v);
      DenseMatch dense;
      {
        ProfileScope part("./matcher");
        dense = matcher.Match({view.image->name, model_image}, {"query:" + names[q], pixels});
      }
      ProfileScope part("./look-up and refinement");
      const auto grey_m = prepared.Get(v, [&] { return model_image; });
      AnchorMatchStats stats;
      auto matches = MatchAnchors(dense, view.anchors, anchors_q, *grey_m, grey_q, anchor_options, o.refinement, &stats);
      DropMaskedMatches(&matches, cv::Mat(), mask_q);
      out.matches += static_cast<int>(matches.size());
      for (const Correspondence& c : matches) {
        const auto it = view.point_of.find(ExactPointKey(c.x1, c.y1));
        if (it == view.point_of.end()) continue;
        if (!seen.emplace(std::make_pair(ExactPointKey(c.x2, c.y2), it->second), points2D.size()).second) continue;
        points2D.emplace_back(c.x2, c.y2);
        points3D.push_back(xyz.at(it->second));
      }
    }
    {
      ProfileScope part("./pose");
      out.pose = EstimateAbsolutePose(points2D, points3D, camera, known, o.pose);
      // An estimated or EXIF focal length (never given parameters) gives way to a model camera that agrees.
      if ((!known || source == "EXIF") && out.pose.posed && o.adopt_model_camera > 0) {
        const double f = out.pose.camera.MeanFocalLength();
        for (const auto& [id, c] : model.cameras) {
          if (c.width != pixels.cols || c.height != pixels.rows ||
              std::abs(c.MeanFocalLength() - f) > o.adopt_model_camera * f) {
            continue;
          }
          const AbsolutePose with_model = EstimateAbsolutePose(points2D, points3D, c, true, o.pose);
          if (with_model.posed && with_model.inliers >= 0.98 * out.pose.inliers &&
              with_model.mean_error_px <= 1.05 * out.pose.mean_error_px) {
            std::ostringstream s;
            s << "model camera " << id << ": " << (known ? "its EXIF focal length, " : "its own estimate, ")
              << std::fixed << std::setprecision(1) << f << " px, agreed";
            source = s.str();
            out.pose = with_model;
            out.focal_estimated = false;
            break;
          }
        }
      }
    }
    out.seconds = timer.ElapsedSeconds();
    std::ostringstream line;
    line << std::fixed << std::setprecision(1);
    if (out.pose.posed) {
      ++result.posed;
      line << names[q] << ": posed, " << out.pose.inliers << " of " << out.pose.correspondences
           << " correspondences inliers (mean " << std::setprecision(2) << out.pose.mean_error_px << " px; "
           << out.neighbors.size() << " model images), f " << std::setprecision(1)
           << out.pose.camera.MeanFocalLength() << " px (" << source << "), " << out.seconds << " s";
      LOG_INFO << line.str();
    } else {
      line << names[q] << ": not posed: " << out.pose.why << " (" << out.matches << " matches with "
           << out.neighbors.size() << " model images)";
      LOG_WARN << line.str();
    }
    result.queries.push_back(std::move(out));
    bar.Advance(1, names[q]);
  }
  bar.Finish();
  WritePoses(result.queries, o.output_path);
  result.seconds = total.ElapsedSeconds();

  JsonObject per_query;
  for (const QueryPose& p : result.queries) {
    JsonObject j;
    std::string list;
    for (const std::string& n : p.neighbors) list += (list.empty() ? "" : " ") + n;
    j.Add("posed", p.pose.posed)
        .Add("inliers", p.pose.inliers)
        .Add("correspondences", p.pose.correspondences)
        .Add("matches", p.matches)
        .Add("mean_error_px", p.pose.mean_error_px)
        .Add("focal_length", p.pose.camera.MeanFocalLength())
        .Add("focal_estimated", p.focal_estimated)
        .Add("model_images", list)
        .Add("seconds", p.seconds);
    if (!p.pose.posed) j.Add("why", p.pose.why);
    per_query.Add(p.name, j);
  }
  JsonObject report;
  report.Add("model_path", o.model_path)
      .Add("image_path", o.image_path)
      .Add("poses_path", o.output_path)
      .Add("queries", static_cast<int64_t>(result.queries.size()))
      .Add("posed", result.posed)
      .Add("seconds", result.seconds)
      .Add("seconds_per_query", result.queries.empty() ? 0.0 : result.seconds / result.queries.size())
      .Add("per_query", per_query)
      .AddJson("profile", Profile::Global().Json());
  WriteFileAtomically(o.report_path, report.Document());
  result.report_path = o.report_path;
  LOG_INFO << result.posed << " of " << result.queries.size() << " queries posed in "
           << FormatDuration(result.seconds) << "; poses " << o.output_path << ", report " << o.report_path;
  return result;
}

void WritePoses(const std::vector<QueryPose>& queries, const std::string& path) {
  std::ostringstream out;
  out << std::setprecision(17);
  for (const QueryPose& p : queries) {
    if (!p.pose.posed) continue;
    const auto& q = p.pose.qvec;
    const auto& t = p.pose.tvec;
    out << p.name << " " << q[0] << " " << q[1] << " " << q[2] << " " << q[3] << " " << t[0] << " " << t[1] << " "
        << t[2] << "\n";
  }
  WriteFileAtomically(path, out.str());
}

std::vector<ModelImage> ReadPoses(const std::string& path) {
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": cannot be read (a poses file: NAME QW QX QY QZ TX TY TZ per line)";
  std::vector<ModelImage> poses;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    std::istringstream tokens(line);
    std::vector<std::string> t;
    for (std::string s; tokens >> s;) t.push_back(s);
    if (t.empty() || t[0][0] == '#') continue;
    if (t.size() < 8) RGM_USER_ERROR << path << ":" << number << ": expected NAME QW QX QY QZ TX TY TZ";
    ModelImage im;
    // The name is what precedes the last seven numbers (names may hold spaces).
    std::string rest = line;
    while (!rest.empty() && std::isspace(static_cast<unsigned char>(rest.back()))) rest.pop_back();
    for (int k = 0; k < 7; ++k) {
      rest.erase(rest.find_last_not_of(" \t") + 1);
      rest.erase(rest.find_last_of(" \t") + 1);
    }
    rest.erase(rest.find_last_not_of(" \t") + 1);
    im.name = rest;
    try {
      for (int k = 0; k < 4; ++k) im.qvec[k] = std::stod(t[t.size() - 7 + k]);
      for (int k = 0; k < 3; ++k) im.tvec[k] = std::stod(t[t.size() - 3 + k]);
    } catch (const std::exception&) {
      RGM_USER_ERROR << path << ":" << number << ": not numbers: " << line;
    }
    im.image_id = static_cast<int64_t>(poses.size()) + 1;
    poses.push_back(im);
  }
  return poses;
}

}  // namespace rgm
