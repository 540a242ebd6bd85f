// The report page's HTML pieces: text escaped for HTML, fixed-point numbers,
// and its charts as inline SVG (a histogram, recall curves).
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace rgm {

// Text for HTML: the four characters that could open markup as entities.
std::string Escape(const std::string& text);
// `value` with `digits` decimals.
std::string Fixed(double value, int digits);

// A histogram of `values` in `bins` bins from `lo` to `hi` (the last one holds everything above), labelled.
std::string SvgHistogram(const std::vector<double>& values, double lo, double hi, int bins, const std::string& label);

// Recall of pair-pose errors against the threshold (0-20 degrees), one line each.
std::string SvgRecall(const std::vector<std::pair<std::string, std::vector<double>>>& series);

}  // namespace rgm
