// rgm pair: dense matching of two images, with everything a user looks at.
#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>
#include <random>

#include "matcher/flow_io.h"
#include "matcher/sampling.h"
#include "plugin/commands.h"
#include "util/match_drawing.h"
#include "plugin/option_groups.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/timer.h"

namespace fs = std::filesystem;

namespace rgm {

int RunPair(int argc, char** argv) {
  std::string image1, image2, output_path;
  DenseMatcherOptions matcher_options;
  SamplingOptions sampling;
  int draw = 400;
  OptionParser p("rgm pair --image1 A --image2 B --output_path DIR [options]\n\n"
                 "Matches two images and writes flow_1to2.flo, flow_2to1.flo (each the size of its source image),\n"
                 "certainty_1.png, certainty_2.png, matches.txt (x1 y1 x2 y2 score, COLMAP pixel convention:\n"
                 "the first pixel's centre at 0.5), matches.png, warped_2to1.png and flow colour pictures.");
  AddImagePairPaths(p, &image1, &image2, true);
  p.AddRequired("output_path", &output_path, "output folder");
  p.Add("draw_matches", &draw, "matches drawn in matches.png");
  AddMatcherOptions(p, &matcher_options);
  AddSamplingOptions(p, &sampling);
  if (!p.Parse(argc, argv)) return 0;
  matcher_options.Check();
  sampling.Check();
  const cv::Mat a = ReadImage(image1), b = ReadImage(image2);
  auto matcher_ptr = MakeMatcher(matcher_options);
  RGMDenseMatcher& matcher = *matcher_ptr;
  LOG_INFO << "matcher: " << matcher.Describe();
  fs::create_directories(output_path);
  Timer timer;
  const DenseMatch m = matcher.Match({image1, a}, {image2, b});
  const double match_seconds = timer.ElapsedSeconds();
  if (sampling.min_certainty < 0) sampling.min_certainty = matcher.CertaintyThreshold();
  const auto matches = SampleMatches(m, sampling);
  const fs::path out(output_path);
  WriteFlo((out / "flow_1to2.flo").string(), m.flow_ab);
  WriteFlo((out / "flow_2to1.flo").string(), m.flow_ba);
  cv::Mat c1, c2;
  m.certainty_ab.convertTo(c1, CV_8U, 255.0);
  m.certainty_ba.convertTo(c2, CV_8U, 255.0);
  WriteImage((out / "certainty_1.png").string(), c1);
  WriteImage((out / "certainty_2.png").string(), c2);
  WriteImage((out / "flow_1to2.png").string(), FlowToColor(m.flow_ab));
  WriteImage((out / "flow_2to1.png").string(), FlowToColor(m.flow_ba));
  {
    std::ofstream txt(out / "matches.txt");
    txt << "# x1 y1 x2 y2 score (pixels, first pixel centre at 0.5)\n";
    for (const auto& c : matches) txt << c.x1 << " " << c.y1 << " " << c.x2 << " " << c.y2 << " " << c.score << "\n";
  }
  WriteImage((out / "matches.png").string(), DrawMatches(ToRgb8(a), ToRgb8(b), matches, draw));
  WriteImage((out / "warped_2to1.png").string(), WarpImage(ToRgb8(b), m.flow_ab, m.certainty_ab));
  LOG_INFO << "matched in " << FormatDuration(match_seconds) << "; " << matches.size() << " matches; mean certainty "
           << cv::mean(m.certainty_ab)[0] << " (1->2), " << cv::mean(m.certainty_ba)[0] << " (2->1); wrote "
           << output_path;
  return 0;
}

}  // namespace rgm
