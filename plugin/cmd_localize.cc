// rgm localize: query photographs posed against a workspace's model.
#include <filesystem>

#include "matcher/factory.h"
#include "pipeline/localize.h"
#include "plugin/commands.h"
#include "plugin/option_groups.h"
#include "util/logging.h"
#include "util/profile.h"

namespace fs = std::filesystem;

namespace rgm {

int RunLocalizeCommand(int argc, char** argv) {
  LocalizeOptions o;
  DenseMatcherOptions matcher_options;
  OptionParser p("rgm localize --workspace_path WS --image_path QUERIES --output_path POSES.txt [options]\n\n"
                 "Poses each photograph of QUERIES against the model of WS (WS/sparse/0), which stays as it is:\n"
                 "matched with RGM against its most similar model images, the matches taken at the model's\n"
                 "observed keypoints (2D-3D), the pose by P3P RANSAC and refinement. The camera: given\n"
                 "(--ImageReader.camera_params), the model's (--Localize.camera_from_model 1), EXIF, or its\n"
                 "focal length estimated. Writes POSES.txt as hloc does (NAME QW QX QY QZ TX TY TZ, world to\n"
                 "camera, posed queries only) and POSES.json (per query: inliers, focal length, or why not posed).");
  AddWorkspacePath(p, &o.workspace_path, "the workspace whose model the queries are posed in");
  AddImagePath(p, &o.image_path, true, "folder of query photographs");
  p.AddRequired("output_path", &o.output_path, "the poses file (hloc's format)");
  p.Add("model_path", &o.model_path, "the model (default: WS/sparse/0)");
  p.Add("model_image_path", &o.model_image_path, "the model's images (default: the image_path of WS/report.json)");
  p.Add("report_path", &o.report_path, "the report (default: the poses file with .json for its extension)");
  AddImageReaderOptions(p, &o.reader);
  AddMaskPath(p, &o.mask_path);
  AddMatcherOptions(p, &matcher_options);
  p.Add("Localize.num_neighbors", &o.num_neighbors, "model images matched with each query at least (the most similar)");
  p.Add("Localize.max_neighbors", &o.max_neighbors,
        "... and more, up to this many, while it has fewer than --Localize.enough_correspondences");
  p.Add("Localize.enough_correspondences", &o.enough_correspondences,
        "2D-3D correspondences after which no more model images are matched");
  p.Add("Localize.snap", &o.snap, "snap the matches' query ends to the query's corners (0: keep the refined ends)");
  p.Add("Localize.camera_from_model", &o.camera_from_model,
        "queries of a model camera's size take that camera (photographs of the model's camera)");
  p.Add("Localize.adopt_model_camera", &o.adopt_model_camera,
        "a query whose focal length was estimated takes a model camera of its size within this share of the "
        "estimate that poses it as well (0: off)");
  p.Add("Localize.max_error", &o.pose.max_error_px, "pixels: RANSAC's inlier threshold");
  p.Add("Localize.min_inliers", &o.pose.min_inliers, "inliers a query needs to be posed");
  p.Add("Localize.max_trials", &o.pose.max_trials, "RANSAC trials at most");
  p.Add("Localize.min_focal_factor", &o.pose.min_focal_factor,
        "an unknown focal length is searched from this times the longer side");
  p.Add("Localize.max_focal_factor", &o.pose.max_focal_factor, "... to this times the longer side");
  if (!p.Parse(argc, argv)) return 0;
  matcher_options.Check();
  o.Check();
  std::error_code ec;
  if (!fs::is_directory(o.image_path, ec)) RGM_USER_ERROR << o.image_path << ": query folder does not exist";
  auto matcher = MakeMatcher(MatcherOptionsFor(MatchStageOptions(), matcher_options));
  const LocalizeResult r = RunLocalize(o, *matcher);
  LOG_INFO << "where the time went:\n" << Profile::Global().Table(r.seconds);
  return 0;
}

}  // namespace rgm
