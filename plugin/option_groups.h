// Option groups shared by several subcommands, under COLMAP's section names
// where COLMAP has them (ImageReader, SiftMatching, Mapper, ...).
#pragma once

#include <memory>
#include <string>

#include "matcher/dense_matcher.h"
#include "pipeline/stages.h"
#include "posegraph/global_mapper.h"
#include "util/options.h"

namespace rgm {

void AddImageReaderOptions(OptionParser& p, ImageReaderOptions* o);
void AddMatcherOptions(OptionParser& p, DenseMatcherOptions* o);
void AddSamplingOptions(OptionParser& p, SamplingOptions* o);
// --match_type exhaustive|sequential|pairs, --match_list_path, --SequentialMatching.*
void AddPairingOptions(OptionParser& p, PairingOptions* o, std::string* match_type);
void AddTrackOptions(OptionParser& p, TrackOptions* o);
// --Keypoints.source, --Anchors.*, --Refinement.* (resolve the source with ParseKeypointSource).
void AddKeypointOptions(OptionParser& p, MatchStageOptions* o, std::string* source);
void AddVerifyOptions(OptionParser& p, VerifyStageOptions* o);
void AddMapOptions(OptionParser& p, MapStageOptions* o);
// --PoseGraph.*: view graph filters and averaging (not the colmap parts).
void AddPoseGraphOptions(OptionParser& p, PoseGraphOptions* o);

// Checks of every group, run by each command right after parsing, before a
// model is loaded or a database touched: a UserError names the first bad
// flag and its value.
void CheckImageReaderOptions(const ImageReaderOptions& o);
void CheckMatcherOptions(const DenseMatcherOptions& o);
void CheckSamplingOptions(const SamplingOptions& o);
void CheckTrackOptions(const TrackOptions& o);
void CheckVerifyOptions(const VerifyStageOptions& o);
// Also asks colmap for its own option lists (`colmap mapper -h`,
// `colmap bundle_adjuster -h`) so a mistyped --Mapper.* or
// --BundleAdjustment.* fails before any matching.
void CheckMapOptions(const MapStageOptions& o);
void CheckPoseGraphOptions(const PoseGraphOptions& o);
// A workspace folder: created when missing; a file there is an error.
void RequireWorkspace(const std::string& path, const char* option);

// The map stage of either type: colmap mapper (incremental) or the pose
// graph with triangulation (global, written to WS/sparse/0 as well).
MapStats RunMapping(const std::string& database_path, const std::string& image_path, const std::string& workspace_path,
                    const MapStageOptions& map, PoseGraphOptions posegraph);

// Applies --match_type to the pairing options (UserError on bad values).
void ResolvePairing(const std::string& match_type, PairingOptions* o);

// The shipped model: next to the binary (../models, ../../models) or in the
// source tree. Empty when not found.
std::string DefaultWeightsPath();

// The RGM matcher from the options, with the shipped model when no weights
// are given (UserError when there is none).
std::unique_ptr<RGMDenseMatcher> MakeMatcher(DenseMatcherOptions options);

}  // namespace rgm
