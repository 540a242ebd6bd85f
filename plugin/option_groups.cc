#include "plugin/option_groups.h"

#include <unistd.h>

#include <filesystem>
#include <set>

#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {

void AddDatabasePath(OptionParser& p, std::string* path, bool required, const std::string& help) {
  p.Add("database_path", path, help);
  if (required) p.Require("database_path");
}

void AddImagePath(OptionParser& p, std::string* path, bool required, const std::string& help) {
  p.Add("image_path", path, help);
  if (required) p.Require("image_path");
}

void AddWorkspacePath(OptionParser& p, std::string* path, const std::string& help) {
  p.AddRequired("workspace_path", path, help);
}

void AddImagePairPaths(OptionParser& p, std::string* image1, std::string* image2, bool required) {
  p.Add("image1", image1, "first image");
  p.Add("image2", image2, "second image");
  if (required) {
    p.Require("image1");
    p.Require("image2");
  }
}

void AddColmapPath(OptionParser& p, ColmapOptions* o) {
  p.Add("colmap_path", &o->binary, "the colmap binary (a name on PATH or a path)");
}

void AddDatabaseSchema(OptionParser& p, std::string* schema) {
  p.Add("database_schema", schema,
        "the COLMAP schema of a new database: 3.8, 3.10, 3.11, 3.12, 4.0 or 4.2 (default: that of --colmap_path)");
}

void AddImageReaderOptions(OptionParser& p, ImageReaderOptions* o) {
  p.Add("ImageReader.camera_model", &o->camera_model, "COLMAP camera model (SIMPLE_RADIAL, PINHOLE, OPENCV, ...)");
  p.Add("ImageReader.single_camera", &o->single_camera, "one camera shared by all images");
  p.Add("ImageReader.single_camera_per_folder", &o->single_camera_per_folder, "one camera per sub-folder");
  p.Add("ImageReader.single_camera_per_image", &o->single_camera_per_image, "one camera per image (the default)");
  p.Add("ImageReader.camera_params", &o->camera_params, "fixed camera parameters, comma-separated, in the model's order");
  p.Add("ImageReader.default_focal_length_factor", &o->default_focal_length_factor,
        "focal length = factor * max(width, height) when EXIF has none");
}

void AddMaskPath(OptionParser& p, std::string* path) {
  p.Add("ImageReader.mask_path", path,
        "folder of masks as COLMAP reads them: NAME.png for image NAME, of its size; no keypoint and no match on its "
        "black pixels");
}

void AddMatcherOptions(OptionParser& p, DenseMatcherOptions* o) {
  p.Add("Matcher.weights_path", &o->weights_path, "RGM weights file (default: the shipped model)");
  p.Add("Matcher.max_image_size", &o->max_image_size, "longer image side at which the network matches");
  p.Add("Matcher.iterations", &o->iterations,
        "refinement iterations at 1/8,1/4,1/2 (default: the model's; where rgm match and reconstruct refine "
        "anchored keypoints at full resolution, none at 1/2)");
  p.Add("Matcher.certainty", &o->certainty, CertaintySourceChoices(),
        "certainty from the uncertainty head, the forward-backward check, their product; auto: head once trained, "
        "else fb");
  p.Add("Matcher.threads", &o->threads, "CPU threads (0: all cores)");
  p.Add("Matcher.max_corr_mb", &o->max_corr_mb,
        "largest 1/8 all-pairs correlation volume kept in memory; larger ones are looked up on the fly");
  p.Add("Matcher.low_memory_mpx", &o->low_memory_mpx,
        "from this many working megapixels on, free large buffers at once (lower peak memory, a little slower; 0: never)");
  p.Add("Matcher.use_cuda", &o->use_cuda, "use CUDA when LibTorch has it");
  p.Add("Matcher.feature_cache_mb", &o->feature_cache_mb,
        "MiB of per-image features (the pyramid and the first 1/8 self-attention) kept for the image's other pairs "
        "(0: recompute for every pair)");
  p.Add("Matcher.min_overlap", &o->min_overlap,
        "overlap check: stop a pair after the coarsest scale, with no matches, when fewer than this fraction "
        "of its pixels pass the forward-backward check there (0: off)");
  p.Add("Matcher.precision", &o->precision, PrecisionChoices(),
        "the network's convolutions, linear layers and attention in bfloat16 on CPU "
        "(flows and correlations stay float32); mixed: bfloat16 but the GRU refinement in float32; auto: where the "
        "CPU has bfloat16 natively (avx512_bf16 / amx), mixed on Intel processors without AMX and bfloat16 on the "
        "others, else float32; or what the workspace's first run recorded, so that every node of a cluster "
        "matches alike");
}

void AddSamplingOptions(OptionParser& p, SamplingOptions* o) {
  p.Add("Sampling.num_matches", &o->num_matches, "matches drawn per pair (both directions)");
  p.Add("Sampling.min_certainty", &o->min_certainty,
        "certainty threshold: pixels below are never drawn (-1: the model's calibrated threshold, 0.5 for the "
        "forward-backward check)");
  p.Add("Sampling.certainty_saturation", &o->certainty_saturation, "certainties above count as 1 (DKM's sample_thresh; above 1: none saturates)");
  p.Add("Sampling.balanced", &o->balanced, "DKM balanced sampling (KDE in the 4-D match space)");
  p.Add("Sampling.kde_bandwidth", &o->kde_bandwidth, "KDE bandwidth in normalised coordinates");
  p.Add("Sampling.lattice_step", &o->lattice_step, "draw only pixels on a lattice of this step (0: any pixel)");
}

void AddKeypointOptions(OptionParser& p, MatchStageOptions* o) {
  AddMaskPath(p, &o->mask_path);
  p.Add("Keypoints.source", &o->keypoints, KeypointSourceChoices(),
        "anchored: corners fixed per image, the flow looked up and refined there; sampled: DKM samples per pair, "
        "merged in cells");
  AnchorOptions& a = o->anchors;
  p.Add("Anchors.max_keypoints", &a.max_keypoints, "corners per image");
  p.Add("Anchors.quality_level", &a.quality_level, "Shi-Tomasi quality, a fraction of the strongest corner");
  p.Add("Anchors.min_distance", &a.min_distance, "pixels between corners");
  p.Add("Anchors.snap_radius", &a.snap_radius, "pixels: a refined match snaps to the other image's corner this close");
  p.Add("Anchors.min_certainty", &a.min_certainty,
        "corners whose flow is less certain are not matched (-1: the model's calibrated threshold, 0.5 for the "
        "forward-backward check)");
  p.Add("Anchors.keep_unsnapped", &a.keep_unsnapped,
        "keep refined matches that found no corner as extra keypoints (merged in --Tracks.cell_size cells)");
  AlignmentOptions& al = o->alignment;
  p.Add("Alignment.enabled", &al.enabled,
        "pairs still weak after the first pass and the guided rounds: hypotheses of how one image sits in the other (homographies), the best "
        "one rendered on one canvas, matched again and composed back; kept when it has more support");
  p.Add("Alignment.min_support", &al.min_support,
        "a first pass with this many matches consistent with one fundamental matrix is kept as it is");
  p.Add("Alignment.from_matches", &al.from_matches, "a hypothesis from the pair's refined matches so far");
  p.Add("Alignment.features", &al.features, AlignmentFeaturesChoices(),
        "scale- and rotation-invariant features for a hypothesis (detected once per image)");
  p.Add("Alignment.max_features", &al.max_features, "features per image");
  p.Add("Alignment.feature_image_size", &al.feature_image_size, "longer side at which the features are detected");
  p.Add("Alignment.sift_contrast_threshold", &al.sift_contrast_threshold,
        "SIFT's contrast threshold (OpenCV's; 0.02 keeps as many features as COLMAP's default)");
  p.Add("Alignment.cross_check", &al.cross_check, "feature matches must be mutual nearest neighbours");
  p.Add("Alignment.min_seeds", &al.min_seeds,
        "a pair still weak after the hypotheses: feature matches consistent with one fundamental matrix needed to "
        "seed matches at the anchors around them (0: no seeds)");
  p.Add("Alignment.seed_radius", &al.seed_radius, "a seed predicts the anchors within this many times its keypoint's size");
  p.Add("Alignment.grow_rounds", &al.grow_rounds,
        "rounds in which the seeded matches grow to the corners around them (local affine maps; 0: none)");
  p.Add("Alignment.grow_radius", &al.grow_radius, "px around a match that a round of growth reaches");
  p.Add("Alignment.seed_max_turn_spread", &al.seed_max_turn_spread,
        "seeds turn within this many degrees of the pair's most common turn (180: any)");
  p.Add("Alignment.search", &al.search,
        "a pair still weak after the hypotheses and the seeds: a coarse search over turns (45-degree steps) and scale "
        "changes (sqrt(2) steps) on the network's own 1/8 features, its best similarity matched as a hypothesis");
  p.Add("Alignment.search_scales", &al.search_scales, "scale steps of sqrt(2) the search tries either way (4: up to 4x)");
  p.Add("Alignment.search_min_inliers", &al.search_min_inliers,
        "cells consistent with one similarity the search's best hypothesis needs to be matched");
  p.Add("Alignment.min_inliers", &al.min_inliers, "homography inliers a hypothesis needs to be matched");
  p.Add("Alignment.max_hypotheses", &al.max_hypotheses, "hypotheses matched by the network per weak pair");
  p.Add("Alignment.min_scale_change", &al.min_scale_change,
        "a hypothesis is matched only when it changes the scale by at least this (either way) ...");
  p.Add("Alignment.min_rotation_deg", &al.min_rotation_deg,
        "... or turns by at least this many degrees: the network holds smaller changes (1 and 0: every hypothesis)");
  p.Add("Guided.enabled", &o->guided.enabled,
        "second pass: matches proposed through third images (anchor chains), verified by refinement in each pair");
  p.Add("Guided.rounds", &o->guided.rounds, "rounds of the guided pass (each chains through the ones before)");
  p.Add("Guided.min_neighbours", &o->guided.min_neighbours, "proposals around a point needed to fit its affine window");
  p.Add("Guided.neighbour_radius", &o->guided.neighbour_radius, "pixels: radius of that neighbourhood");
  p.Add("KeypointAdjustment.enabled", &o->adjustment.enabled,
        "move each track's keypoints onto its reference view's point by refinement (multi-view, after merging)");
  p.Add("KeypointAdjustment.max_move", &o->adjustment.max_move, "pixels a keypoint may move");
  p.Add("KeypointAdjustment.max_match_error", &o->adjustment.max_match_error,
        "pixels: after adjustment, a match whose re-refinement lands farther than this from its keypoint is dropped "
        "(0: keep every match)");
  RefinementOptions& r = o->refinement;
  p.Add("Refinement.enabled", &r.enabled, "refine every match by Lucas-Kanade at the original resolution");
  p.Add("Refinement.window", &r.window, "window side in pixels (odd)");
  p.Add("Refinement.levels", &r.levels, "pyramid levels (1: full resolution only)");
  p.Add("Refinement.max_iterations", &r.max_iterations, "Gauss-Newton iterations per level");
  p.Add("Refinement.affine", &r.affine, "warp each window by the local affine map of the flow");
  p.Add("Refinement.max_fb_error", &r.max_fb_error, "pixels: the backward refinement must return this close");
  p.Add("Refinement.min_ncc", &r.min_ncc, "normalised cross-correlation a refined match needs");
  p.Add("Refinement.min_eigenvalue", &r.min_eigenvalue, "smallest structure-tensor eigenvalue of a window (grey^2/px^2)");
  p.Add("Refinement.max_shift", &r.max_shift, "pixels: refinement may move a match at most this far");
  p.Add("Refinement.keep_unrefined", &r.keep_unrefined,
        "keep matches whose refinement fails, unrefined, with a lower score (else drop them)");
  p.Add("Refinement.unrefined_score_factor", &r.unrefined_score_factor, "score factor of unrefined matches");
  p.Add("Refinement.image_cache_mb", &o->refinement.image_cache_mb, "MiB of prepared full-resolution images kept in memory");
}

void AddPairingOptions(OptionParser& p, PairingOptions* o) {
  p.Add("match_type", &o->mode, PairingModeChoices(),
        "which pairs (auto: every pair up to --Retrieval.num_neighbors + 1 images, retrieval above; pairs: "
        "--match_list_path; retrieval: --Retrieval.*)");
  p.Add("match_list_path", &o->match_list_path, "file of image-name pairs, one 'name1 name2' per line (COLMAP's format)");
  p.Add("SequentialMatching.overlap", &o->overlap, "sequential: images matched after each image");
  p.Add("SequentialMatching.quadratic_overlap", &o->quadratic_overlap, "sequential: also match images 2^k apart");
  RetrievalOptions& r = o->retrieval;
  p.Add("Retrieval.num_neighbors", &r.num_neighbors, "retrieval: most similar images matched with each image");
  p.Add("Retrieval.sequential_neighbors", &r.sequential_neighbors,
        "retrieval: also match each image with the next this many in name order");
  p.Add("Retrieval.vocabulary_size", &r.vocabulary_size,
        "retrieval: VLAD clusters of the global descriptor (clustered from the images themselves)");
  p.Add("Retrieval.features_per_image", &r.features_per_image, "retrieval: local features per image used to cluster");
}

// The section keeps the name users already have (--Tracks.*).
void AddKeypointMergeOptions(OptionParser& p, KeypointMergeOptions* o) {
  p.Add("Tracks.cell_size", &o->cell_size, "pixels: locations closer than this merge into one keypoint");
  p.Add("Tracks.max_keypoints", &o->max_keypoints, "keypoints kept per image (the best supported)");
}

void AddVerifyOptions(OptionParser& p, VerifyStageOptions* o) {
  p.Add("SiftMatching.max_error", &o->geometry.max_error, "RANSAC inlier threshold in pixels");
  p.Add("SiftMatching.confidence", &o->geometry.confidence, "RANSAC confidence");
  p.Add("SiftMatching.max_num_trials", &o->geometry.max_num_trials, "RANSAC trials at most");
  p.Add("SiftMatching.min_inlier_ratio", &o->geometry.min_inlier_ratio, "assumed minimum inlier ratio (bounds the trials)");
  p.Add("SiftMatching.min_num_inliers", &o->geometry.min_num_inliers, "inliers a verified pair needs");
  p.Add("TwoViewGeometry.compute_relative_pose", &o->geometry.compute_relative_pose, "store qvec/tvec of each pair");
  p.Add("TwoViewGeometry.detect_watermark", &o->geometry.detect_watermark, "detect watermark pairs");
  p.Add("TwoViewGeometry.cycle_check", &o->cycle_check,
        "leave out verified pairs whose relative rotation contradicts most of their triangles through third images");
  p.Add("TwoViewGeometry.max_cycle_error", &o->max_cycle_error_deg, "degrees: the cycle check's triangle tolerance");
}

void AddMapOptions(OptionParser& p, MapStageOptions* o) {
  AddColmapPath(p, &o->colmap);
  p.Add("bundle_adjust", &o->bundle_adjust,
        "run colmap bundle_adjuster on the largest model after the mapper (whose last step is already a bundle "
        "adjustment; any --BundleAdjustment.* option runs it too, and on the global path replaces rgm's own)");
  p.Add("Retriangulation.max_error", &o->retriangulation_max_error,
        "pixels; > 0: second pass of colmap point_triangulator (merge/complete/filter at this error) and "
        "bundle_adjuster on the model (0: off)");
  p.Add("Mapper.type", &o->type, MapperTypeChoices(),
        "global (rgm's: rotation and position averaging, then colmap point_triangulator and robust bundle "
        "adjustment; right on repeated facades where colmap mapper can build a wrong model), incremental (colmap "
        "mapper, with --bundle_adjust and --Retriangulation.*) or glomap (COLMAP 4's global_mapper, on a copy of "
        "the database; options --GlobalMapper.*)");
  p.Add("Mapper.from_scratch", &o->from_scratch,
        "map every image again; off: a workspace whose model lacks images of the database extends that model "
        "(colmap mapper --input_path)");
  p.Add("Mapper.carry_max_shift", &o->carry_max_shift_px,
        "pixels: extending a model, each observation moves to the nearest rewritten keypoint within this");
  p.PassThrough("Mapper.", &o->colmap.mapper_options);
  p.PassThrough("BundleAdjustment.", &o->colmap.ba_options);
  p.PassThrough("BundleAdjustmentCeres.", &o->colmap.ba_options);  // COLMAP 4
  p.PassThrough("GlobalMapper.", &o->colmap.global_mapper_options);  // --Mapper.type glomap
  AddGlobalMapperOptions(p, &o->global);
}

void RequireWorkspace(const std::string& path, const char* option) {
  std::error_code ec;
  if (path.empty()) RGM_USER_ERROR << "missing --" << option;
  if (fs::exists(path, ec) && !fs::is_directory(path, ec)) {
    RGM_USER_ERROR << path << ": --" << option << " names a file, not a folder";
  }
  fs::create_directories(path, ec);
  if (ec) RGM_USER_ERROR << path << ": cannot create the folder given by --" << option << " (" << ec.message() << ")";
}

void AddGlobalMapperOptions(OptionParser& p, GlobalMapperOptions* o) {
  p.Add("PoseGraph.min_num_inliers", &o->view_graph.min_num_inliers, "edges need this many verified inliers");
  p.Add("PoseGraph.self_calibrate", &o->view_graph.self_calibrate,
        "estimate the focal length of cameras without a prior from the fundamental matrices");
  p.Add("PoseGraph.refine_calibration", &o->view_graph.refine_calibration,
        "then refine those focal lengths jointly from every pair's inliers (Sampson distances)");
  p.Add("PoseGraph.share_alike_cameras", &o->view_graph.share_alike_cameras,
        "cameras without a prior focal length of the same model, size and database intrinsics (one camera per image "
        "of one body) calibrated and adjusted as one");
  p.Add("PoseGraph.calibration_max_pair_error_px", &o->view_graph.calibration.max_pair_error_px,
        "pairs whose median Sampson distance after calibration is above this are dropped");
  p.Add("PoseGraph.max_cycle_error_deg", &o->view_graph.max_cycle_error_deg,
        "rotation triangles composing to more than this are inconsistent");
  p.Add("PoseGraph.max_edge_rotation_error_deg", &o->max_edge_rotation_error_deg,
        "edges this far from the averaged rotations are dropped");
  p.Add("PoseGraph.recheck_triangle_drops", &o->recheck_triangle_drops,
        "edges the triangle filter dropped come back when they agree with the averaged rotations within "
        "max_edge_rotation_error_deg, and the rotations are averaged again");
  p.Add("PoseGraph.rotation_loss_scale_deg", &o->rotation.loss_scale_deg, "Cauchy scale of rotation averaging");
  p.Add("PoseGraph.rotation_spanning_tree", &o->rotation.spanning_tree_start,
        "start rotation averaging from the maximum spanning tree of the pairs' inlier counts too, and keep it unless "
        "the chordal start explains 1.5x as many inliers (0: the chordal start alone)");
  p.Add("PoseGraph.positioning", &o->positioning, PositioningChoices(),
        "cameras and points together from the tracks, or camera centres alone from the edges");
  p.Add("PoseGraph.position_loss_scale", &o->translation.loss_scale, "pseudo-Huber scale of position averaging");
  p.Add("PoseGraph.max_direction_error_deg", &o->translation.max_direction_error_deg,
        "edges whose direction the positions contradict by more are dropped, then positions are solved again");
  p.Add("PoseGraph.bundle_adjust", &o->bundle_adjust,
        "rgm's robust global bundle adjustment (Huber; rounds with tightening reprojection filters): of the jointly "
        "positioned cameras and points, and in each triangulation round in place of colmap bundle_adjuster");
  p.Add("PoseGraph.bundle_rounds", &o->bundle.rounds, "at most this many adjust-and-filter rounds");
  p.Add("PoseGraph.bundle_loss_scale_px", &o->bundle.loss_scale_px, "pixels: Huber scale of the reprojection error");
  p.Add("PoseGraph.bundle_max_reprojection_error_px", &o->bundle.max_reprojection_error_px,
        "pixels: observations over this (3x, 2x in the first rounds) are dropped between rounds");
  p.Add("PoseGraph.principal_point_max_sigma_deg", &o->bundle.principal_point_max_sigma_deg,
        "degrees: a camera's principal point (a camera of two or more images) is refined where the adjustment pins "
        "it to this (its standard deviation as an angle at the focal length) ... (0: always held, as colmap holds it)");
  p.Add("PoseGraph.principal_point_min_shift_deg", &o->bundle.principal_point_min_shift_deg,
        "degrees: ... and freeing it would move it at least this far ...");
  p.Add("PoseGraph.principal_point_max_shift_deg", &o->bundle.principal_point_max_shift_deg,
        "degrees: ... and at most this far (farther, the views trade it against a common pitch or the focal length); "
        "else held where the database has it");
  p.Add("PoseGraph.bundle_max_angle_error_deg", &o->bundle.max_angle_error_deg,
        "observations whose ray misses its positioned point by more are dropped before the adjustment");
  p.Add("PoseGraph.max_tracks_per_image", &o->global_positioning.max_tracks_per_image,
        "tracks kept for positioning while one of their images has fewer (longest first)");
  p.Add("PoseGraph.triangulation_rounds", &o->triangulation_rounds,
        "at most this many rounds of point_triangulator + bundle adjustment (the first permissive after centre-only "
        "positioning); they stop earlier when the poses stop changing");
  p.Add("PoseGraph.triangulation_max_error_px", &o->model_check.triangulation_max_error_px,
        "pixels: before the rounds, inliers farther than this from the posed model's epipolar lines are left out of "
        "triangulation (in a copy of the database; 0: no check, no copy)");
  p.Add("PoseGraph.pair_check_error_px", &o->model_check.pair_check_error_px,
        "pixels: ... and a pair whose inliers lie beyond this from them in more than ...");
  p.Add("PoseGraph.pair_max_off_share", &o->model_check.pair_max_off_share,
        "... this share is left out whole (unless an image would lose its last pair of 30 inliers; 1: none)");
  p.Add("PoseGraph.converged_rotation_deg", &o->converged_rotation_deg,
        "degrees: the rounds stop when a round moves the poses' rotations less than this (median) ...");
  p.Add("PoseGraph.converged_centre_share", &o->converged_centre_share,
        "... and their centres less than this share of the scene (median)");
  p.Add("PoseGraph.two_view_tracks_max_images", &o->two_view_tracks_max_images,
        "models of at most this many images also triangulate the tracks of two views, which colmap ignores by "
        "default (an explicit --Mapper.tri_ignore_two_view_tracks wins; 0: never)");
}

void AddReportOptions(OptionParser& p, ReportPageOptions* o) {
  p.Add("Report.weakest_links", &o->weakest_links,
        "verified pairs between registered images with the fewest inliers, shown with their match pictures");
  p.Add("Report.pairs_per_unregistered", &o->pairs_per_unregistered, "best pairs shown for each unregistered image");
  p.Add("Report.thumbnail_side", &o->thumbnail_side, "pixels: longer side of the thumbnails");
  p.Add("Report.picture_width", &o->picture_width, "pixels: width of a match picture");
}

}  // namespace rgm
