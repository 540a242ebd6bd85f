// rgm posegraph: initial poses of every image from the database's view graph.
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "plugin/commands.h"
#include "pipeline/reconstruction.h"
#include "plugin/option_groups.h"
#include "util/files.h"
#include "util/json.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {

int RunPoseGraphCommand(int argc, char** argv) {
  std::string database_path, output_path, image_path;
  GlobalMapperOptions o;
  ColmapOptions colmap;  // --triangulate
  bool triangulate = false;
  OptionParser p(
      "rgm posegraph --database_path DB --output_path OUT [--triangulate --image_path IMAGES] [options]\n\n"
      "Pose-graph initialisation from the verified two-view geometries of any COLMAP database (3.8 to 4.2; rgm's\n"
      "or COLMAP's SIFT pipeline): focal lengths without a prior calibrated from every pair's inliers,\n"
      "relative poses from E (or F, H with the intrinsics), triangle-cycle filtering, rotation averaging\n"
      "(chordal + robust Ceres), cameras and points positioned together from the tracks (or camera centres\n"
      "alone, LUD), then a robust bundle adjustment of those cameras and points. Writes OUT/posegraph.g2o, OUT/initial/ (COLMAP text model) and OUT/report.json; with\n"
      "--triangulate also OUT/sparse/0 from rounds of colmap point_triangulator + rgm's robust bundle\n"
      "adjustment (colmap bundle_adjuster with --BundleAdjustment.* or --PoseGraph.bundle_adjust 0) until the\n"
      "poses stop changing. --gt_path measures every step against true cameras.");
  AddDatabasePath(p, &database_path);
  p.AddRequired("output_path", &output_path, "output folder");
  AddImagePath(p, &image_path, false, "the image folder (needed by --triangulate)");
  p.Add("triangulate", &triangulate, "triangulate and bundle-adjust the initial poses with colmap");
  p.Add("gt_path", &o.ground_truth_path,
        "ground-truth cameras (a COLMAP model): every step measured against them, in the log and report.json");
  AddColmapPath(p, &colmap);
  AddGlobalMapperOptions(p, &o);
  p.PassThrough("Mapper.", &colmap.mapper_options);
  p.PassThrough("BundleAdjustment.", &colmap.ba_options);
  p.PassThrough("BundleAdjustmentCeres.", &colmap.ba_options);  // COLMAP 4
  if (!p.Parse(argc, argv)) return 0;
  o.Check();
  if (triangulate) {
    CheckOption(!image_path.empty(), "image_path", "''", "is needed by --triangulate");
    colmap.Check("point_triangulator");
  }
  RequireWorkspace(output_path, "output_path");
  const FileLock lock = LockWorkspace(output_path);
  colmap.log_path = (fs::path(output_path) / "colmap.log").string();
  const GlobalMapperResult r =
      RunGlobalMapper(database_path, image_path, output_path, o, triangulate ? &colmap : nullptr);

  const std::string report_path = RunReport().GlobalMapper(r, o).Write(output_path);
  LOG_INFO << r.initial.images.size() << "/" << r.images_in_database << " images posed; report " << report_path;
  return 0;
}

}  // namespace rgm
