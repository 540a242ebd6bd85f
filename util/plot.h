// Line charts as PNG (OpenCV drawing; no plotting library on the machine):
// training curves and pose-error recall curves.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace rgm {

struct PlotSeries {
  std::string label;
  std::vector<double> x, y;
  cv::Scalar colour = cv::Scalar(200, 60, 0);  // RGB
  bool markers = false;                        // dots at the samples
  int thickness = 2;
};

struct PlotOptions {
  std::string title, x_label, y_label;
  bool log_y = false;
  // Axis ranges; NaN: from the data.
  double x_min = NAN, x_max = NAN, y_min = NAN, y_max = NAN;
  int width = 900, height = 500;
};

// Throws UserError naming the file when it cannot be written.
void WriteLinePlot(const std::vector<PlotSeries>& series, const PlotOptions& options, const std::string& path);

}  // namespace rgm
