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

// Where a query's camera came from. Given parameters and a model camera are
// kept; an EXIF focal length or an estimate may give way to a model camera
// that agrees (LocalizeOptions::adopt_model_camera).
enum class CameraSource { kGiven, kModel, kExif, kEstimated };

struct QueryCamera {
  Camera camera;
  CameraSource source = CameraSource::kEstimated;
  std::string label;  // for the log: "given", "model camera 1", "EXIF", "estimated", ...
  bool FocalKnown() const { return source != CameraSource::kEstimated; }
};

// The camera of a query of `size`, in the order of LocalizeOptions.
QueryCamera CameraOfQuery(const std::string& path, const cv::Size& size, const LocalizeOptions& o,
                          const Model& model) {
  const int model_id = static_cast<int>(CameraModelByName(o.reader.camera_model).id);
  if (!o.reader.camera_params.empty()) {
    Camera c = MakeCamera(model_id, size.width, size.height, 1.0);
    c.params = ParseCameraParams(o.reader.camera_params, model_id);
    return {c, CameraSource::kGiven, "given"};
  }
  if (o.camera_from_model) {
    for (const auto& [id, c] : model.cameras) {
      if (c.width == size.width && c.height == size.height) {
        return {c, CameraSource::kModel, "model camera " + std::to_string(id)};
      }
    }
  }
  if (const auto exif = ReadExifFocalLengthPixels(path, size.width, size.height)) {
    return {MakeCamera(model_id, size.width, size.height, *exif), CameraSource::kExif, "EXIF"};
  }
  return {MakeCamera(model_id, size.width, size.height,
                     o.reader.default_focal_length_factor * std::max(size.width, size.height)),
          CameraSource::kEstimated, "estimated"};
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
  const std::string path = ReadJsonFile(report).String("image_path");
  if (path.empty()) RGM_USER_ERROR << report << ": names no image_path: pass --model_image_path";
  return path;
}

std::string ModelPathOf(const LocalizeOptions& o) {
  return o.model_path.empty() ? (fs::path(o.workspace_path) / "sparse" / "0").string() : o.model_path;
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
  const std::string model = ModelPathOf(*this);
  if (!fs::is_directory(model, ec)) RGM_USER_ERROR << model << ": model folder does not exist";
  if (!fs::is_directory(image_path, ec)) RGM_USER_ERROR << image_path << ": query folder does not exist";
}

namespace {

// One run of rgm localize. RunLocalize calls its steps in order.
class LocalizeRun {
 public:
  LocalizeRun(const LocalizeOptions& given, DenseMatcherInterface& matcher)
      : o_(given), matcher_(matcher),
        prepared_(given.refinement.levels, static_cast<int64_t>(given.refinement.image_cache_mb) << 20) {}

  void Settings();                // the options' defaults resolved, the output's folder made
  void LoadModel();               // the model, each image's observed keypoints
  void CheckInputs();             // every query and model image there before any matching
  void Retrieve();                // each query's model images, most similar first
  QueryPose Localize(size_t q);   // one query matched and posed
  LocalizeResult Finish(std::vector<QueryPose> queries);  // the poses file and the report
  size_t NumQueries() const { return names_.size(); }
  const std::string& QueryName(size_t q) const { return names_[q]; }

 private:
  cv::Mat ModelPixels(int v) {
    return *decoded_.Get(v, [&] { return ReadImage((fs::path(o_.model_image_path) / views_[v].image->name).string()); });
  }
  // The query's 2D-3D correspondences from its model images, each (query corner, point) once.
  void Correspond(size_t q, const cv::Mat& pixels, const RefinementImage& grey, const cv::Mat& mask, QueryPose* out,
                  std::vector<Eigen::Vector2d>* points2D, std::vector<Eigen::Vector3d>* points3D);
  // An EXIF or estimated focal length gives way to a model camera of the
  // query's size that agrees and poses it as well; true when one did.
  bool AdoptModelCamera(const cv::Size& size, const std::vector<Eigen::Vector2d>& points2D,
                        const std::vector<Eigen::Vector3d>& points3D, QueryCamera* camera, AbsolutePose* pose) const;

  LocalizeOptions o_;
  DenseMatcherInterface& matcher_;
  Timer total_;
  Model model_;
  std::unordered_map<int64_t, Eigen::Vector3d> xyz_;
  std::vector<ModelView> views_;
  std::vector<std::string> names_;
  std::vector<std::vector<int>> neighbors_;
  LruCache<int, cv::Mat> decoded_{256ll << 20, [](const cv::Mat& m) { return static_cast<int64_t>(m.total() * m.elemSize()); }};
  RefinementImageCache prepared_;
};

void LocalizeRun::Settings() {
  o_.model_path = ModelPathOf(o_);
  if (o_.model_image_path.empty()) o_.model_image_path = ModelImagePath(o_.workspace_path);
  if (o_.report_path.empty()) o_.report_path = DefaultReportPath(o_.output_path);
  if (o_.anchors.min_certainty < 0) o_.anchors.min_certainty = matcher_.CertaintyThreshold();
  std::error_code ec;
  if (!fs::is_directory(o_.model_image_path, ec)) {
    RGM_USER_ERROR << o_.model_image_path << ": the model's image folder does not exist (--model_image_path)";
  }
  const fs::path parent = fs::path(o_.output_path).parent_path();
  if (!parent.empty()) fs::create_directories(parent, ec);
  if (ec) RGM_USER_ERROR << o_.output_path << ": cannot create its folder (" << ec.message() << ")";
  matcher_.SetFullResolution(false);
}

void LocalizeRun::LoadModel() {
  model_ = ReadModel(o_.model_path);
  if (model_.images.size() < 2) RGM_USER_ERROR << o_.model_path << ": the model has fewer than 2 registered images";
  for (const ModelPoint& p : model_.points) xyz_[p.point3D_id] = p.xyz;
  for (const auto& [id, image] : model_.images) {
    ModelView v;
    v.image = &image;
    for (size_t k = 0; k < image.points2D.size(); ++k) {
      if (k >= image.point3D_ids.size() || image.point3D_ids[k] < 0 || !xyz_.count(image.point3D_ids[k])) continue;
      const std::array<float, 2> a = {static_cast<float>(image.points2D[k].x()), static_cast<float>(image.points2D[k].y())};
      v.anchors.push_back(a);
      v.point_of[ExactPointKey(a[0], a[1])] = image.point3D_ids[k];
    }
    views_.push_back(std::move(v));
  }
}

void LocalizeRun::CheckInputs() {
  // Queries readable, large enough, their masks there and of their size.
  names_ = ListImages(o_.image_path);
  for (const std::string& name : names_) {
    const std::string path = (fs::path(o_.image_path) / name).string();
    const cv::Size size = ReadImageSize(path);
    RequireMatchableSize(path, size);
    if (!o_.mask_path.empty()) ReadMask(o_.mask_path, name, size);
  }
  std::error_code ec;
  for (const ModelView& v : views_) {
    const std::string path = (fs::path(o_.model_image_path) / v.image->name).string();
    if (!fs::exists(path, ec)) {
      RGM_USER_ERROR << path << ": an image of the model " << o_.model_path << " is not in --model_image_path "
                     << o_.model_image_path;
    }
  }
  LOG_INFO << names_.size() << " queries against " << model_.images.size() << " model images and "
           << model_.points.size() << " points (" << o_.model_path << ")";
}

void LocalizeRun::Retrieve() {
  // The queries' and the model images' descriptors together (one vocabulary).
  const int m = static_cast<int>(views_.size());
  neighbors_.assign(names_.size(), {});
  if (m <= o_.max_neighbors) {
    for (auto& n : neighbors_) {
      for (int v = 0; v < m; ++v) n.push_back(v);
    }
    return;
  }
  ProfileScope scope("localize/retrieval");
  ProgressBar bar("retrieval features", m + static_cast<int64_t>(names_.size()), "images");
  std::vector<cv::Mat> local;
  for (int v = 0; v < m; ++v) {
    local.push_back(matcher_.LocalFeatures({views_[v].image->name, ModelPixels(v)}));
    bar.Advance(1, views_[v].image->name);
  }
  for (const std::string& name : names_) {
    local.push_back(matcher_.LocalFeatures({"query:" + name, ReadImage((fs::path(o_.image_path) / name).string())}));
    bar.Advance(1, name);
  }
  bar.Finish();
  const cv::Mat d = GlobalDescriptors(local, o_.retrieval);
  for (size_t q = 0; q < names_.size(); ++q) {
    std::vector<std::pair<double, int>> scored;
    for (int v = 0; v < m; ++v) scored.emplace_back(-d.row(m + static_cast<int>(q)).dot(d.row(v)), v);
    std::sort(scored.begin(), scored.end());
    for (int k = 0; k < o_.max_neighbors; ++k) neighbors_[q].push_back(scored[k].second);
  }
}

void LocalizeRun::Correspond(size_t q, const cv::Mat& pixels, const RefinementImage& grey, const cv::Mat& mask,
                             QueryPose* out, std::vector<Eigen::Vector2d>* points2D,
                             std::vector<Eigen::Vector3d>* points3D) {
  AnchorOptions anchor_options = o_.anchors;
  AnchorPoints anchors_q;
  if (o_.snap) {
    anchors_q = KeepUnmasked(DetectAnchors(grey, o_.anchors), mask);
  } else {
    anchor_options.keep_unsnapped = true;  // the refined ends, no corners to snap to
  }
  std::map<std::pair<uint64_t, int64_t>, size_t> seen;
  for (int v : neighbors_[q]) {
    if (static_cast<int>(out->neighbors.size()) >= o_.num_neighbors &&
        static_cast<int>(points2D->size()) >= o_.enough_correspondences) {
      break;
    }
    const ModelView& view = views_[v];
    out->neighbors.push_back(view.image->name);
    const cv::Mat model_image = ModelPixels(v);
    DenseMatch dense;
    {
      ProfileScope part("./matcher");
      dense = matcher_.Match({view.image->name, model_image}, {"query:" + names_[q], pixels});
    }
    ProfileScope part("./look-up and refinement");
    const auto grey_m = prepared_.Get(v, [&] { return model_image; });
    AnchorMatchStats stats;
    auto matches = MatchAnchors(dense, view.anchors, anchors_q, *grey_m, grey, anchor_options, o_.refinement, &stats);
    DropMaskedMatches(&matches, cv::Mat(), mask);
    out->matches += static_cast<int>(matches.size());
    for (const Correspondence& c : matches) {
      const auto it = view.point_of.find(ExactPointKey(c.x1, c.y1));
      if (it == view.point_of.end()) continue;
      if (!seen.emplace(std::make_pair(ExactPointKey(c.x2, c.y2), it->second), points2D->size()).second) continue;
      points2D->emplace_back(c.x2, c.y2);
      points3D->push_back(xyz_.at(it->second));
    }
  }
}

bool LocalizeRun::AdoptModelCamera(const cv::Size& size, const std::vector<Eigen::Vector2d>& points2D,
                                   const std::vector<Eigen::Vector3d>& points3D, QueryCamera* camera,
                                   AbsolutePose* pose) const {
  const bool adoptable = camera->source == CameraSource::kExif || camera->source == CameraSource::kEstimated;
  if (!adoptable || !pose->posed || o_.adopt_model_camera <= 0) return false;
  const double f = pose->camera.MeanFocalLength();
  for (const auto& [id, c] : model_.cameras) {
    if (c.width != size.width || c.height != size.height || std::abs(c.MeanFocalLength() - f) > o_.adopt_model_camera * f) {
      continue;
    }
    const AbsolutePose with_model = EstimateAbsolutePose(points2D, points3D, c, true, o_.pose);
    if (!with_model.posed || with_model.inliers < 0.98 * pose->inliers ||
        with_model.mean_error_px > 1.05 * pose->mean_error_px) {
      continue;
    }
    std::ostringstream label;
    label << "model camera " << id << ": "
          << (camera->source == CameraSource::kExif ? "its EXIF focal length, " : "its own estimate, ") << std::fixed
          << std::setprecision(1) << f << " px, agreed";
    *camera = {c, CameraSource::kModel, label.str()};
    *pose = with_model;
    return true;
  }
  return false;
}

QueryPose LocalizeRun::Localize(size_t q) {
  ProfileScope scope("localize/queries");
  Timer timer;
  QueryPose out;
  out.name = names_[q];
  const std::string path = (fs::path(o_.image_path) / names_[q]).string();
  const cv::Mat pixels = ReadImage(path);
  const RefinementImage grey(pixels, o_.refinement.levels);
  const cv::Mat mask = o_.mask_path.empty() ? cv::Mat() : ReadMask(o_.mask_path, names_[q], pixels.size());
  QueryCamera camera = CameraOfQuery(path, pixels.size(), o_, model_);
  std::vector<Eigen::Vector2d> points2D;
  std::vector<Eigen::Vector3d> points3D;
  Correspond(q, pixels, grey, mask, &out, &points2D, &points3D);
  {
    ProfileScope part("./pose");
    out.pose = EstimateAbsolutePose(points2D, points3D, camera.camera, camera.FocalKnown(), o_.pose);
    AdoptModelCamera(pixels.size(), points2D, points3D, &camera, &out.pose);
  }
  out.focal_estimated = !camera.FocalKnown();
  out.seconds = timer.ElapsedSeconds();
  std::ostringstream line;
  line << std::fixed << std::setprecision(1);
  if (out.pose.posed) {
    line << names_[q] << ": posed, " << out.pose.inliers << " of " << out.pose.correspondences
         << " correspondences inliers (mean " << std::setprecision(2) << out.pose.mean_error_px << " px; "
         << out.neighbors.size() << " model images), f " << std::setprecision(1) << out.pose.camera.MeanFocalLength()
         << " px (" << camera.label << "), " << out.seconds << " s";
    LOG_INFO << line.str();
  } else {
    line << names_[q] << ": not posed: " << out.pose.why << " (" << out.matches << " matches with "
         << out.neighbors.size() << " model images)";
    LOG_WARN << line.str();
  }
  return out;
}

LocalizeResult LocalizeRun::Finish(std::vector<QueryPose> queries) {
  LocalizeResult result;
  result.queries = std::move(queries);
  for (const QueryPose& p : result.queries) result.posed += p.pose.posed ? 1 : 0;
  WritePoses(result.queries, o_.output_path);
  result.seconds = total_.ElapsedSeconds();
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
  report.Add("model_path", o_.model_path)
      .Add("image_path", o_.image_path)
      .Add("poses_path", o_.output_path)
      .Add("queries", static_cast<int64_t>(result.queries.size()))
      .Add("posed", result.posed)
      .Add("seconds", result.seconds)
      .Add("seconds_per_query", result.queries.empty() ? 0.0 : result.seconds / result.queries.size())
      .Add("per_query", per_query)
      .AddJson("profile", Profile::Global().Json());
  WriteFileAtomically(o_.report_path, report.Document());
  result.report_path = o_.report_path;
  LOG_INFO << result.posed << " of " << result.queries.size() << " queries posed in "
           << FormatDuration(result.seconds) << "; poses " << o_.output_path << ", report " << o_.report_path;
  return result;
}

}  // namespace

LocalizeResult RunLocalize(const LocalizeOptions& options, DenseMatcherInterface& matcher) {
  options.Check();
  LocalizeRun run(options, matcher);
  run.Settings();
  run.LoadModel();
  run.CheckInputs();
  run.Retrieve();
  std::vector<QueryPose> queries;
  ProgressBar bar("localizing", static_cast<int64_t>(run.NumQueries()), "queries");
  for (size_t q = 0; q < run.NumQueries(); ++q) {
    queries.push_back(run.Localize(q));
    bar.Advance(1, run.QueryName(q));
  }
  bar.Finish();
  return run.Finish(std::move(queries));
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
