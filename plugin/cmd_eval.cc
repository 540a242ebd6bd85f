// rgm eval flow | pose | sfm | recall_plot: measuring matches, poses and reconstructions.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "matcher/flow_io.h"
#include "pipeline/localize.h"
#include "sfm/metrics.h"
#include "sfm/pose_eval.h"
#include "util/plot.h"
#include "plugin/commands.h"
#include "plugin/option_groups.h"
#include "synth/photo_bank.h"
#include "train/datasets.h"
#include "train/flow_eval.h"
#include "train/loss.h"
#include "train/sources.h"
#include "util/image_io.h"
#include "util/files.h"
#include "util/json.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

void PrintRow(const std::string& name, const FlowMetrics& m, const FlowMetrics& zero) {
  std::cout << std::fixed << std::setprecision(2) << name << "  AEPE " << m.epe << " px  PCK-1/3/5 " << 100 * m.pck1
            << " / " << 100 * m.pck3 << " / " << 100 * m.pck5 << " %   (zero flow: AEPE " << zero.epe << ", PCK-5 "
            << 100 * zero.pck5 << " %)  [" << m.count << " valid px]" << std::endl;
}


// How well the certainty ranks the flow: the valid pixels it calls certain
// (from the model's threshold) and their error, and the error of the most
// certain quarter.
void PrintCertaintyRow(const CertaintyRanking& r) {
  std::cout << std::fixed << std::setprecision(2) << "  certainty: " << 100 * r.certain_fraction
            << " % of valid px >= " << r.threshold << ", their AEPE " << r.certain_epe << " px; most certain quarter: AEPE "
            << r.top_quarter_epe << " px, PCK-3 " << 100 * r.top_quarter_pck3 << " %" << std::endl;
}

int RunEvalFlow(int argc, char** argv) {
  std::string image1, image2, flo, kitti, homography, output_path;
  int synthetic = 0;
  DenseMatcherOptions matcher_options;
  OptionParser p("rgm eval flow (--image1 A --image2 B (--flo F | --kitti_flow K | --homography H) | --synthetic N)\n\n"
                 "AEPE and PCK-1/3/5 of the matcher's flow A->B at the original resolution against a .flo file,\n"
                 "a KITTI 16-bit flow PNG or a homography (OpenCV XML); or on N held-out synthetic pairs (photos\n"
                 "and seeds that training never sees). Zero flow is printed beside as the baseline.");
  AddImagePairPaths(p, &image1, &image2, false);
  p.Add("flo", &flo, "ground truth: Middlebury .flo");
  p.Add("kitti_flow", &kitti, "ground truth: KITTI flow PNG");
  p.Add("homography", &homography, "ground truth: homography image1 -> image2 (OpenCV FileStorage)");
  p.Add("synthetic", &synthetic, "evaluate on this many held-out synthetic pairs instead");
  p.Add("output_path", &output_path,
        "folder for the predicted flow (.flo) and a picture of ground truth, prediction and error");
  AddMatcherOptions(p, &matcher_options);
  if (!p.Parse(argc, argv, 3)) return 0;
  auto matcher_ptr = MakeMatcher(matcher_options);
  RGMDenseMatcher& matcher = *matcher_ptr;
  LOG_INFO << "matcher: " << matcher.Describe();

  if (synthetic > 0) {
    const FlowEvaluation e = EvaluateSyntheticFlow(matcher, synthetic);
    PrintRow("synthetic (" + std::to_string(synthetic) + " held-out pairs)", e.metrics, e.zero);
    return 0;
  }

  if (image1.empty() || image2.empty()) RGM_USER_ERROR << "give --image1 and --image2 (or --synthetic N)";
  const int sources = !flo.empty() + !kitti.empty() + !homography.empty();
  if (sources != 1) RGM_USER_ERROR << "give exactly one of --flo, --kitti_flow, --homography";
  const cv::Mat a = ReadImage(image1), b = ReadImage(image2);
  cv::Mat gt, valid;
  if (!flo.empty()) {
    gt = ReadFlo(flo);
    valid = cv::Mat::ones(gt.size(), CV_8U);
  } else if (!kitti.empty()) {
    gt = ReadKittiFlow(kitti, &valid);
  } else {
    gt = FlowFromHomography(ReadHomography(homography), a.size(), b.size(), &valid);
  }
  if (gt.size() != a.size()) {
    RGM_USER_ERROR << "ground truth is " << gt.cols << "x" << gt.rows << " but " << image1 << " is " << a.cols << "x"
                   << a.rows;
  }
  const DenseMatch m = matcher.Match({image1, a}, {image2, b});
  const FlowEvaluation e = EvaluateFlowPair(m, gt, valid, matcher.CertaintyThreshold());
  // The certainty line first: scripts read the summary row as the last line.
  if (e.metrics.count > 0) PrintCertaintyRow(e.ranking);
  PrintRow(fs::path(image1).filename().string(), e.metrics, e.zero);
  if (!output_path.empty()) {
    std::error_code ec;
    fs::create_directories(output_path, ec);
    if (ec) RGM_USER_ERROR << output_path << ": cannot create the output folder (" << ec.message() << ")";
    const std::string name = fs::path(image1).stem().string();
    WriteFlo((fs::path(output_path) / (name + ".flo")).string(), m.flow_ab);
    const std::string picture = (fs::path(output_path) / (name + ".png")).string();
    WriteImage(picture, FlowEvaluationPicture(a, b, m.flow_ab, gt, valid, e.epe));
    LOG_INFO << "wrote " << picture << " (image 1 | ground truth | prediction / image 2 | - | error 0-10 px)";
  }
  return 0;
}

const std::vector<double> kAucThresholds = {5, 10, 20};

// --gt_path (required), --errors_path, --report_path of eval pose and sfm.
void AddGroundTruthOptions(OptionParser& p, std::string* gt_path, std::string* errors_path, std::string* report_path) {
  p.AddRequired("gt_path", gt_path, "ground-truth model folder (cameras, images; text or binary)");
  p.Add("errors_path", errors_path, "write the per-pair errors as CSV");
  p.Add("report_path", report_path, "write the summary as JSON");
}

void PrintPoseSummary(const std::string& what, const std::vector<PairPoseError>& pairs) {
  const auto errors = Errors(pairs);
  const auto auc = PoseAuc(errors, kAucThresholds);
  int failures = 0;
  std::vector<double> finite;
  for (double e : errors) std::isinf(e) ? ++failures : (finite.push_back(e), 0);
  std::printf("%s: %zu pairs, %d failed\n  AUC@5/10/20: %.1f / %.1f / %.1f\n  median error %.2f deg (of the posed pairs)\n",
              what.c_str(), pairs.size(), failures, auc[0], auc[1], auc[2], finite.empty() ? NAN : Median(finite));
}

// The pair-pose summary every eval report starts with.
JsonObject PoseJson(const std::vector<PairPoseError>& pairs) {
  const auto errors = Errors(pairs);
  const auto auc = PoseAuc(errors, kAucThresholds);
  int failures = 0;
  for (double e : errors) failures += std::isinf(e) ? 1 : 0;
  JsonObject json;
  json.Add("pairs", pairs.size()).Add("failed_pairs", failures).Add("auc5", auc[0]).Add("auc10", auc[1]).Add("auc20", auc[2]);
  return json;
}

Model ReadGroundTruth(const std::string& path) {
  std::error_code ec;
  if (!fs::is_directory(path, ec)) RGM_USER_ERROR << path << ": ground-truth model folder does not exist";
  Model gt = ReadModel(path);
  if (gt.images.size() < 2) RGM_USER_ERROR << path << ": the ground truth has fewer than 2 images";
  return gt;
}

int RunEvalPose(int argc, char** argv) {
  std::string database_path, gt_path, errors_path, report_path;
  DatabasePoseEvalOptions o;
  OptionParser p("rgm eval pose --database_path DB --gt_path GT [--errors_path E.csv] [--report_path R.json]\n\n"
                 "Relative-pose AUC@5/10/20 of a database's verified matches (rgm's or COLMAP SIFT's) for every\n"
                 "pair of the ground-truth images (a COLMAP model folder): E by RANSAC with the true intrinsics\n"
                 "at 0.5 px / mean focal, error = max(rotation, translation-direction angle); pairs without\n"
                 "matches are failures (LoFTR / DKM protocol).");
  AddDatabasePath(p, &database_path);
  AddGroundTruthOptions(p, &gt_path, &errors_path, &report_path);
  p.Add("ransac_threshold", &o.ransac_threshold, "RANSAC threshold in pixels");
  p.Add("verified", &o.verified, "use the verified inliers (false: the raw matches)");
  if (!p.Parse(argc, argv, 3)) return 0;
  o.Check();
  RequireDatabase(database_path);
  const Model gt = ReadGroundTruth(gt_path);
  Database db(database_path);
  const auto pairs = EvaluateDatabasePoses(db, gt, o);
  PrintPoseSummary(database_path, pairs);
  if (!errors_path.empty()) WritePairErrors(pairs, errors_path);
  if (!report_path.empty()) {
    WriteFileAtomically(report_path, PoseJson(pairs).Inline() + "\n");
  }
  return 0;
}

int RunEvalSfm(int argc, char** argv) {
  std::string model_path, gt_path, errors_path, report_path;
  OptionParser p("rgm eval sfm --model_path WS/sparse/0 --gt_path GT [--errors_path E.csv] [--report_path R.json]\n\n"
                 "A reconstruction against ground-truth cameras (matched by image name): registered images, the\n"
                 "pair-wise relative-pose AUC@5/10/20 (unregistered images make failed pairs), and rotation and\n"
                 "camera-centre errors after a similarity alignment of the centres.");
  p.AddRequired("model_path", &model_path, "the model folder (text or binary)");
  AddGroundTruthOptions(p, &gt_path, &errors_path, &report_path);
  if (!p.Parse(argc, argv, 3)) return 0;
  std::error_code ec;
  if (!fs::is_directory(model_path, ec)) RGM_USER_ERROR << model_path << ": model folder does not exist";
  const Model model = ReadModel(model_path);
  const Model gt = ReadGroundTruth(gt_path);
  const auto pairs = PairwisePoseErrors(model, gt);
  const AbsoluteErrors abs = CompareToGroundTruth(model, gt);
  std::printf("registered images: %d / %d\n", abs.registered, abs.total);
  PrintPoseSummary(model_path, pairs);
  auto stat = [](const std::vector<double>& v, bool max) -> double {
    if (v.empty()) return NAN;
    return max ? *std::max_element(v.begin(), v.end()) : Median(v);
  };
  if (!abs.rotation_deg.empty()) {
    std::printf("  after similarity alignment: rotation error median %.3f max %.3f deg; centre error median %.4f "
                "max %.4f (%.3f%% / %.3f%% of the ground-truth extent %.3f)\n",
                stat(abs.rotation_deg, false), stat(abs.rotation_deg, true), stat(abs.centre_error, false),
                stat(abs.centre_error, true), 100 * stat(abs.centre_error, false) / abs.scene_size,
                100 * stat(abs.centre_error, true) / abs.scene_size, abs.scene_size);
  } else {
    std::printf("  fewer than 3 registered images: no alignment\n");
  }
  if (!errors_path.empty()) WritePairErrors(pairs, errors_path);
  if (!report_path.empty()) {
    const ModelSummary summary = Summarise(model);
    JsonObject json;
    json.Add("registered_images", abs.registered)
        .Add("images", abs.total)
        .Add("points", summary.num_points)
        .Add("mean_track_length", summary.mean_track_length)
        .Add("mean_reprojection_error", summary.mean_reprojection_error);
    const JsonObject pose = PoseJson(pairs);
    json.Merge(pose);
    json.Add("rotation_error_median_deg", stat(abs.rotation_deg, false))
        .Add("rotation_error_max_deg", stat(abs.rotation_deg, true))
        .Add("centre_error_median", stat(abs.centre_error, false))
        .Add("centre_error_max", stat(abs.centre_error, true))
        .Add("scene_extent", abs.scene_size);
    WriteFileAtomically(report_path, json.Inline() + "\n");
  }
  return 0;
}

int RunEvalRecallPlot(int argc, char** argv) {
  std::string inputs, labels, output_path, title = "relative pose error recall";
  double max_error = 20;
  OptionParser p("rgm eval recall_plot --input_paths A.csv,B.csv --labels A,B --output_path recall.png\n\n"
                 "Recall curves (share of pairs with error below a threshold) of per-pair error files written by\n"
                 "rgm eval pose / sfm --errors_path, in one PNG.");
  p.AddRequired("input_paths", &inputs, "comma-separated error CSV files");
  p.Add("labels", &labels, "comma-separated legend labels (default: the file names)");
  p.AddRequired("output_path", &output_path, "the PNG to write");
  p.Add("title", &title, "plot title");
  p.Add("max_error", &max_error, "largest threshold on the x axis, degrees");
  if (!p.Parse(argc, argv, 3)) return 0;
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    std::stringstream ss(s);
    std::string item;
    while (std::getline(ss, item, ',')) out.push_back(item);
    return out;
  };
  const auto files = split(inputs);
  auto names = split(labels);
  if (!labels.empty() && names.size() != files.size()) RGM_USER_ERROR << "--labels needs one label per input";
  const std::vector<cv::Scalar> colours = {{0, 90, 200}, {220, 40, 20}, {30, 150, 30}, {150, 60, 170}};
  std::vector<PlotSeries> series;
  for (size_t k = 0; k < files.size(); ++k) {
    std::vector<double> e = Errors(ReadPairErrors(files[k]));
    std::sort(e.begin(), e.end());
    PlotSeries s;
    const auto auc = PoseAuc(e, kAucThresholds);
    std::ostringstream label;
    label << std::fixed << std::setprecision(1) << (labels.empty() ? fs::path(files[k]).stem().string() : names[k])
          << " (AUC@5 " << auc[0] << ")";
    s.label = label.str();
    s.colour = colours[k % colours.size()];
    const int steps = 400;
    for (int i = 0; i <= steps; ++i) {
      const double t = max_error * i / steps;
      s.x.push_back(t);
      s.y.push_back(e.empty() ? 0.0
                              : 100.0 * (std::upper_bound(e.begin(), e.end(), t) - e.begin()) / e.size());
    }
    series.push_back(s);
  }
  PlotOptions o;
  o.title = title;
  o.x_label = "pose error threshold (deg)";
  o.y_label = "pairs below (%)";
  o.x_min = 0, o.x_max = max_error, o.y_min = 0, o.y_max = 100;
  WriteLinePlot(series, o, output_path);
  LOG_INFO << "wrote " << output_path;
  return 0;
}

}  // namespace


int RunEvalLocalize(int argc, char** argv) {
  std::string poses_path, model_path, gt_path, query_path, errors_path, report_path;
  OptionParser p("rgm eval localize --poses POSES.txt --model_path WS/sparse/0 --gt_path GT [--image_path QUERIES]\n\n"
                 "Localised queries (rgm localize's poses file) against ground-truth cameras: the relative-pose\n"
                 "AUC@5/10/20 of every pair of a query with a model image (a query not posed fails its pairs),\n"
                 "and each query's rotation and centre error after the similarity that aligns the model's\n"
                 "centres to the ground truth. The queries: the photographs of --image_path, else the poses'.");
  p.AddRequired("poses", &poses_path, "the poses file (NAME QW QX QY QZ TX TY TZ)");
  p.AddRequired("model_path", &model_path, "the model the queries were posed in");
  p.Add("image_path", &query_path, "the query folder: queries missing from the poses count as failures");
  AddGroundTruthOptions(p, &gt_path, &errors_path, &report_path);
  if (!p.Parse(argc, argv, 3)) return 0;
  const Model model = ReadModel(model_path);
  const Model gt = ReadGroundTruth(gt_path);
  const std::vector<ModelImage> poses = ReadPoses(poses_path);
  std::vector<std::string> queries;
  if (!query_path.empty()) {
    queries = ListImages(query_path);
  } else {
    for (const ModelImage& q : poses) queries.push_back(q.name);
  }
  const std::set<std::string> query_set(queries.begin(), queries.end());
  Model combined;
  for (const auto& [id, im] : model.images) {
    if (!query_set.count(im.name)) combined.images[id] = im;
  }
  int64_t next_id = combined.images.empty() ? 1 : combined.images.rbegin()->first + 1;
  for (ModelImage q : poses) {
    if (!query_set.count(q.name)) continue;
    q.image_id = next_id++;
    combined.images[q.image_id] = q;
  }
  // The ground truth of the queries and the model's images, so that pairs are (query, model image) or (query, query).
  Model truth;
  int gt_queries = 0;
  std::set<std::string> model_names;
  for (const auto& [id, im] : model.images) model_names.insert(im.name);
  for (const auto& [id, im] : gt.images) {
    if (query_set.count(im.name)) ++gt_queries;
    if (query_set.count(im.name) || model_names.count(im.name)) truth.images[id] = im;
  }
  if (gt_queries == 0) RGM_USER_ERROR << gt_path << ": holds none of the " << queries.size() << " queries";
  std::vector<PairPoseError> pairs;
  for (const PairPoseError& e : PairwisePoseErrors(combined, truth)) {
    if (query_set.count(e.name1) != query_set.count(e.name2)) pairs.push_back(e);
  }
  int posed = 0;
  for (const ModelImage& q : poses) posed += query_set.count(q.name) ? 1 : 0;
  std::printf("queries posed: %d / %d (%d in the ground truth)\n", posed, static_cast<int>(queries.size()), gt_queries);
  PrintPoseSummary("query - model image pairs", pairs);
  // Absolute errors: the model's centres aligned to the truth, the queries carried along.
  std::vector<Eigen::Vector3d> src, dst;
  std::map<std::string, const ModelImage*> truth_by_name;
  for (const auto& [id, im] : truth.images) truth_by_name[im.name] = &im;
  for (const auto& [id, im] : combined.images) {
    if (query_set.count(im.name) || !truth_by_name.count(im.name)) continue;
    src.push_back(im.Center());
    dst.push_back(truth_by_name[im.name]->Center());
  }
  std::vector<double> rotation, centre;
  if (src.size() >= 3) {
    const Similarity sim = AlignPoints(src, dst);
    Eigen::Vector3d lo = dst.front(), hi = dst.front();
    for (const auto& d : dst) lo = lo.cwiseMin(d), hi = hi.cwiseMax(d);
    const double extent = (hi - lo).norm();
    for (const auto& [id, im] : combined.images) {
      if (!query_set.count(im.name) || !truth_by_name.count(im.name)) continue;
      const ModelImage& t = *truth_by_name[im.name];
      centre.push_back((sim.Apply(im.Center()) - t.Center()).norm() / extent);
      rotation.push_back(RotationAngleDeg(im.R() * sim.R.transpose() * t.R().transpose()));
    }
    if (!centre.empty()) {
      std::printf("  queries after aligning the model to the truth: rotation error median %.3f max %.3f deg; centre "
                  "error median %.3f%% max %.3f%% of the model images' extent\n",
                  Median(rotation), *std::max_element(rotation.begin(), rotation.end()), 100 * Median(centre),
                  100 * *std::max_element(centre.begin(), centre.end()));
    }
  }
  if (!errors_path.empty()) WritePairErrors(pairs, errors_path);
  if (!report_path.empty()) {
    JsonObject json;
    json.Add("queries", queries.size()).Add("posed", posed).Merge(PoseJson(pairs));
    if (!centre.empty()) {
      json.Add("rotation_error_median_deg", Median(rotation)).Add("centre_error_median_share", Median(centre));
    }
    WriteFileAtomically(report_path, json.Inline() + "\n");
  }
  return 0;
}

int RunEval(int argc, char** argv) {
  const std::string usage =
      "usage: rgm eval SUBCOMMAND [options]   (rgm eval SUBCOMMAND --help)\n"
      "  flow         dense-matching AEPE / PCK against ground-truth flow, a homography or held-out synthetic pairs\n"
      "  pose         relative-pose AUC@5/10/20 of a database's matches against ground-truth cameras\n"
      "  sfm          a reconstruction against ground-truth cameras\n"
      "  localize     rgm localize's poses against ground-truth cameras\n"
      "  recall_plot  PNG of pose-error recall curves from --errors_path files\n";
  const std::string sub = argc >= 3 ? argv[2] : "";
  if (sub == "flow") return RunEvalFlow(argc, argv);
  if (sub == "pose") return RunEvalPose(argc, argv);
  if (sub == "sfm") return RunEvalSfm(argc, argv);
  if (sub == "localize") return RunEvalLocalize(argc, argv);
  if (sub == "recall_plot") return RunEvalRecallPlot(argc, argv);
  if (sub == "--help" || sub == "-h") {
    std::cout << usage;
    return 0;
  }
  RGM_USER_ERROR << (sub.empty() ? "missing subcommand" : "unknown subcommand '" + sub + "'") << "\n" << usage;
  return 1;
}

}  // namespace rgm
