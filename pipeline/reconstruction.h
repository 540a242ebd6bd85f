// `rgm reconstruct` as a library (GLOMAP's controller): the stages in their
// order, each announced and timed, then WS/report.json. The commands only
// parse and check their flags and call this (or one stage of stages.h).
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "matcher/dense_matcher.h"
#include "pipeline/report_page.h"
#include "pipeline/stages.h"
#include "global/global_mapper.h"
#include "util/json.h"

namespace rgm {

struct ReconstructionOptions {
  std::string image_path;
  std::string workspace_path;
  std::string database_path;  // "": WS/database.db
  std::string database_schema;  // a new database's COLMAP schema ("": that of map.colmap's binary)
  ImageReaderOptions reader;
  DenseMatcherOptions matcher;
  MatchStageOptions match;
  VerifyStageOptions verify;
  MapStageOptions map;
  bool report_page = true;   // WS/report.html at the end (pipeline/report_page.h)
  ReportPageOptions report;  // its paths are the run's; gt_path optional
  bool skip_database = false, skip_match = false, skip_verify = false, skip_map = false;

  // Every stage's options (the map stage's, colmap included, unless it is
  // skipped): the command calls it right after parsing, so a bad flag fails
  // before a model is loaded or a file written; RunReconstruction again.
  void Check() const;
};

struct ReconstructionResult {
  int64_t images = 0;
  ImportStats import;
  MatchStats match;
  VerifyStats verify;
  MapStats map;  // of WS/sparse/0: the new model, or (map skipped) the one already there
  std::vector<std::pair<std::string, double>> stage_seconds;
  double total_seconds = 0;
  std::string report_path;
  std::string page_path;  // WS/report.html ("" when not written)
};

// Runs the stages that are not skipped (each stage checks its options again);
// takes WS/.rgm.lock and DB.lock for its lifetime; writes WS/report.json
// and logs the profile.
ReconstructionResult RunReconstruction(const ReconstructionOptions& options);

// WS/report.json of the commands that write a workspace (reconstruct, map,
// posegraph), one builder: each part adds its keys.
class RunReport {
 public:
  RunReport& Model(const MapStats& map);
  RunReport& Matching(const MatchStats& match, int64_t matched_pairs, int64_t verified_pairs);
  RunReport& GlobalMapper(const GlobalMapperResult& result, const GlobalMapperOptions& options);
  // Seconds per stage (also made the parents of the profile's sections), the
  // profile and the total.
  RunReport& Times(const std::vector<std::pair<std::string, double>>& stage_seconds, double total_seconds);
  JsonObject& json() { return json_; }
  // FOLDER/report.json, written whole; returns its path.
  std::string Write(const std::string& folder) const;

 private:
  JsonObject json_;
};

}  // namespace rgm
