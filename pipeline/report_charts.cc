#include "pipeline/report_charts.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <map>
#include <sstream>

namespace rgm {

std::string Escape(const std::string& text) {
  static const std::map<char, const char*> kEntities = {{'<', "&lt;"}, {'>', "&gt;"}, {'&', "&amp;"}, {'"', "&quot;"}};
  std::string out;
  for (const char c : text) {
    const auto it = kEntities.find(c);
    if (it == kEntities.end()) out += c;
    else out += it->second;
  }
  return out;
}

std::string Fixed(double value, int digits) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(digits) << value;
  return out.str();
}

std::string SvgHistogram(const std::vector<double>& values, double lo, double hi, int bins, const std::string& label) {
  std::vector<int> counts(bins, 0);
  for (const double v : values) {
    const int b = std::clamp(static_cast<int>((v - lo) / (hi - lo) * bins), 0, bins - 1);
    ++counts[b];
  }
  const int most = std::max(1, *std::max_element(counts.begin(), counts.end()));
  const double w = 440.0 / bins;
  std::ostringstream svg;
  svg << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"480\" height=\"200\" role=\"img\">"
      << "<rect width=\"480\" height=\"200\" fill=\"#fff\"/>";
  for (int b = 0; b < bins; ++b) {
    const double h = 150.0 * counts[b] / most;
    svg << "<rect x=\"" << Fixed(30 + b * w, 1) << "\" y=\"" << Fixed(170 - h, 1) << "\" width=\""
        << Fixed(std::max(1.0, w - 1), 1) << "\" height=\"" << Fixed(h, 1) << "\" fill=\"#4a7ab0\"><title>"
        << counts[b] << "</title></rect>";
  }
  svg << "<line x1=\"30\" y1=\"170\" x2=\"470\" y2=\"170\" stroke=\"#333\"/>"
      << "<text x=\"30\" y=\"186\" font-size=\"11\">" << Fixed(lo, 1) << "</text>"
      << "<text x=\"470\" y=\"186\" font-size=\"11\" text-anchor=\"end\">" << Fixed(hi, 1) << "+</text>"
      << "<text x=\"250\" y=\"198\" font-size=\"11\" text-anchor=\"middle\">" << Escape(label) << "</text>"
      << "<text x=\"30\" y=\"14\" font-size=\"11\">" << most << " at most</text></svg>";
  return svg.str();
}

// Recall of pair-pose errors against the threshold (0-20 degrees), one line each.
std::string SvgRecall(const std::vector<std::pair<std::string, std::vector<double>>>& series) {
  static const char* kColours[] = {"#c0392b", "#2471a3", "#229954"};
  std::ostringstream svg;
  svg << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"480\" height=\"240\" role=\"img\">"
      << "<rect width=\"480\" height=\"240\" fill=\"#fff\"/>"
      << "<line x1=\"40\" y1=\"200\" x2=\"460\" y2=\"200\" stroke=\"#333\"/>"
      << "<line x1=\"40\" y1=\"20\" x2=\"40\" y2=\"200\" stroke=\"#333\"/>";
  for (int t = 0; t <= 20; t += 5) {
    svg << "<text x=\"" << 40 + t * 21 << "\" y=\"215\" font-size=\"11\" text-anchor=\"middle\">" << t << "</text>";
  }
  svg << "<text x=\"250\" y=\"232\" font-size=\"11\" text-anchor=\"middle\">pose error threshold (degrees)</text>"
      << "<text x=\"36\" y=\"24\" font-size=\"11\" text-anchor=\"end\">1</text>"
      << "<text x=\"36\" y=\"200\" font-size=\"11\" text-anchor=\"end\">0</text>";
  for (size_t s = 0; s < series.size() && s < 3; ++s) {
    const std::vector<double>& e = series[s].second;
    svg << "<polyline fill=\"none\" stroke=\"" << kColours[s] << "\" stroke-width=\"2\" points=\"";
    for (int step = 0; step <= 200; ++step) {
      const double t = step * 0.1;
      const double recall =
          e.empty() ? 0.0 : static_cast<double>(std::count_if(e.begin(), e.end(), [&](double v) { return v <= t; })) /
                                e.size();
      svg << Fixed(40 + t * 21, 1) << "," << Fixed(200 - 180 * recall, 1) << " ";
    }
    svg << "\"/><text x=\"300\" y=\"" << 150 + 16 * s << "\" font-size=\"12\" fill=\"" << kColours[s] << "\">"
        << Escape(series[s].first) << "</text>";
  }
  return svg.str() + "</svg>";
}

}  // namespace rgm
