// rgm report: WS/report.html for any workspace (rgm's, or one whose database
// and model came from COLMAP's SIFT pipeline).
#include <string>

#include "pipeline/report_page.h"
#include "plugin/commands.h"
#include "plugin/option_groups.h"
#include "util/logging.h"

namespace rgm {

int RunReportCommand(int argc, char** argv) {
  ReportPageOptions o;
  OptionParser p("rgm report --workspace_path WS [--database_path DB] [--image_path IMAGES] [--gt_path GT]\n\n"
                 "Writes WS/report.html (and the pictures in WS/report_files/): a page that opens offline with\n"
                 "the summary, the view graph as an image-by-image matrix, a row per image, the weakest links\n"
                 "and the images that did not register with their best pairs' match pictures, track-length and\n"
                 "error histograms and the profile; with --gt_path (a COLMAP model of the true cameras) pose\n"
                 "errors per image and the pair-pose recall curve. Reads WS/sparse/0 and WS/report.json when\n"
                 "present.");
  AddWorkspacePath(p, &o.workspace_path, "the workspace (its sparse/0 and report.json are read)");
  AddDatabasePath(p, &o.database_path, false, "the database (default: WS/database.db)");
  AddImagePath(p, &o.image_path, false, "the images, for thumbnails and match pictures (default: report.json's)");
  p.Add("gt_path", &o.gt_path, "ground-truth cameras (a COLMAP model folder)");
  AddReportOptions(p, &o);
  if (!p.Parse(argc, argv)) return 0;
  o.Check();
  const ReportPage page = WriteReportPage(o);
  LOG_INFO << page.path << ": " << page.images << " images, "
           << (page.has_model ? std::to_string(page.registered) + " registered" : "no model in WS/sparse/0") << ", "
           << page.files.size() << " pictures";
  if (!page.unregistered.empty()) {
    std::string names;
    for (const std::string& n : page.unregistered) names += (names.empty() ? "" : ", ") + n;
    LOG_INFO << "not registered: " << names;
  }
  return 0;
}

}  // namespace rgm
