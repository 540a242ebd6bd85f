#include "sfm/pairing.h"

#include <algorithm>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "util/logging.h"

namespace rgm {
namespace {

std::vector<std::pair<int, int>> Exhaustive(int n) {
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) pairs.emplace_back(i, j);
  return pairs;
}

// Image indices in name order (COLMAP's order for sequential matching).
std::vector<int> NameOrder(const std::vector<std::string>& names) {
  std::vector<int> order(names.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return names[a] < names[b]; });
  return order;
}

std::vector<std::pair<int, int>> Sequential(const std::vector<std::string>& names, const PairingOptions& o) {
  const std::vector<int> order = NameOrder(names);
  std::set<std::pair<int, int>> seen;
  std::vector<std::pair<int, int>> pairs;
  auto add = [&](int a, int b) {
    const auto key = std::minmax(a, b);
    if (a != b && seen.insert(key).second) pairs.emplace_back(a, b);
  };
  const int n = static_cast<int>(order.size());
  for (int i = 0; i < n; ++i) {
    for (int k = 1; k <= o.overlap && i + k < n; ++k) add(order[i], order[i + k]);
    if (o.quadratic_overlap) {
      for (int k = 0; k < o.overlap; ++k) {
        const long step = 1L << k;
        if (i + step >= n) break;
        add(order[i], order[i + step]);
      }
    }
  }
  return pairs;
}

std::vector<std::pair<int, int>> FromFile(const std::vector<std::string>& names, const std::string& path) {
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": pairs file cannot be read";
  std::map<std::string, int> index;
  for (size_t i = 0; i < names.size(); ++i) index[names[i]] = static_cast<int>(i);
  std::set<std::pair<int, int>> seen;
  std::vector<std::pair<int, int>> pairs;
  std::string line;
  int line_number = 0;
  while (std::getline(in, line)) {
    ++line_number;
    const size_t start = line.find_first_not_of(" \t\r");
    if (start == std::string::npos || line[start] == '#') continue;
    std::istringstream s(line);
    std::string a, b;
    if (!(s >> a >> b)) RGM_USER_ERROR << path << ":" << line_number << ": expected two image names";
    auto ia = index.find(a), ib = index.find(b);
    if (ia == index.end()) RGM_USER_ERROR << path << ":" << line_number << ": unknown image '" << a << "'";
    if (ib == index.end()) RGM_USER_ERROR << path << ":" << line_number << ": unknown image '" << b << "'";
    if (ia->second == ib->second) RGM_USER_ERROR << path << ":" << line_number << ": pairs an image with itself";
    if (seen.insert(std::minmax(ia->second, ib->second)).second) pairs.emplace_back(ia->second, ib->second);
  }
  if (pairs.empty()) RGM_USER_ERROR << path << ": pairs file names no pairs";
  return pairs;
}

}  // namespace

const ChoiceTable<PairingMode>& PairingModeChoices() {
  static const ChoiceTable<PairingMode> table = {{"auto", PairingMode::kAuto},
                                                 {"exhaustive", PairingMode::kExhaustive},
                                                 {"sequential", PairingMode::kSequential},
                                                 {"pairs", PairingMode::kPairs},
                                                 {"retrieval", PairingMode::kRetrieval}};
  return table;
}

void PairingOptions::Check() const {
  switch (mode) {
    case PairingMode::kExhaustive:
      break;
    case PairingMode::kAuto:
      retrieval.Check();
      break;
    case PairingMode::kSequential:
      CheckOption(overlap >= 1, "SequentialMatching.overlap", overlap, "must be at least 1");
      break;
    case PairingMode::kPairs:
      CheckOption(!match_list_path.empty(), "match_list_path", "''", "must name a file for --match_type pairs");
      break;
    case PairingMode::kRetrieval:
      retrieval.Check();
      break;
  }
}

PairingMode ResolvedPairingMode(const PairingOptions& o, int num_images, bool retrieval_available) {
  if (o.mode != PairingMode::kAuto) return o.mode;
  return num_images - 1 <= o.retrieval.num_neighbors || !retrieval_available ? PairingMode::kExhaustive
                                                                             : PairingMode::kRetrieval;
}

std::vector<std::pair<int, int>> MakePairs(const std::vector<std::string>& names, const PairingOptions& o,
                                           const cv::Mat* descriptors) {
  o.Check();
  switch (ResolvedPairingMode(o, static_cast<int>(names.size()))) {
    case PairingMode::kAuto:
      break;  // resolved above
    case PairingMode::kExhaustive:
      return Exhaustive(static_cast<int>(names.size()));
    case PairingMode::kRetrieval:
      RGM_CHECK(descriptors && descriptors->rows == static_cast<int>(names.size()))
          << "retrieval pairing needs descriptors";
      return RetrievalPairs(*descriptors, o.retrieval, NameOrder(names));
    case PairingMode::kSequential:
      return Sequential(names, o);
    case PairingMode::kPairs:
      return FromFile(names, o.match_list_path);
  }
  RGM_CHECK(false) << "unknown pairing mode";
  return {};
}

}  // namespace rgm
