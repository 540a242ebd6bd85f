// Option groups shared by several subcommands, under COLMAP's section names
// where COLMAP has them (ImageReader, SiftMatching, Mapper, ...).
#pragma once

#include <memory>
#include <string>

#include "matcher/dense_matcher.h"
#include "matcher/factory.h"
#include "pipeline/report_page.h"
#include "pipeline/stages.h"
#include "global/global_mapper.h"
#include "util/options.h"

namespace rgm {

// The paths every command names the same way; `required` ones make Parse
// fail with a clear message when absent.
void AddDatabasePath(OptionParser& p, std::string* path, bool required = true,
                     const std::string& help = "the database file");
void AddImagePath(OptionParser& p, std::string* path, bool required = true, const std::string& help = "the image folder");
void AddWorkspacePath(OptionParser& p, std::string* path, const std::string& help = "output folder");
// --image1, --image2: the two images of a pair.
void AddImagePairPaths(OptionParser& p, std::string* image1, std::string* image2, bool required);
// --colmap_path
void AddColmapPath(OptionParser& p, ColmapOptions* o);
// --database_schema: the COLMAP version whose schema a new database gets.
void AddDatabaseSchema(OptionParser& p, std::string* schema);

void AddImageReaderOptions(OptionParser& p, ImageReaderOptions* o);
void AddMatcherOptions(OptionParser& p, DenseMatcherOptions* o);
// --ImageReader.mask_path (matcher/masks.h).
void AddMaskPath(OptionParser& p, std::string* path);
void AddSamplingOptions(OptionParser& p, SamplingOptions* o);
// --match_type exhaustive|sequential|pairs|retrieval, --match_list_path, --SequentialMatching.*, --Retrieval.*
void AddPairingOptions(OptionParser& p, PairingOptions* o);
void AddKeypointMergeOptions(OptionParser& p, KeypointMergeOptions* o);
// --Keypoints.source, --Anchors.*, --Refinement.*, --Guided.*, --KeypointAdjustment.*
void AddKeypointOptions(OptionParser& p, MatchStageOptions* o);
void AddVerifyOptions(OptionParser& p, VerifyStageOptions* o);
// --colmap_path, --bundle_adjust, --Retriangulation.*, --Mapper.type, --Mapper.* and
// --BundleAdjustment.* (passed through to colmap), --PoseGraph.* (the global path)
void AddMapOptions(OptionParser& p, MapStageOptions* o);
// --PoseGraph.*: view graph filters and averaging (not the colmap parts).
void AddGlobalMapperOptions(OptionParser& p, GlobalMapperOptions* o);

// --Report.*: what the report page shows.
void AddReportOptions(OptionParser& p, ReportPageOptions* o);

// A workspace folder: created when missing; a file there is an error.
void RequireWorkspace(const std::string& path, const char* option);

}  // namespace rgm
