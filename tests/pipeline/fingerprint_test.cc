// Each options struct whose fields change the match stage's results owns a
// Fingerprint(): a cached pair or a database's keypoints are reused only under
// the same one. Every result-changing field, changed, changes it; threads,
// paths and cache sizes do not. The size checks fail when a field is added,
// so that whoever adds it decides here whether it changes results.
#include <gtest/gtest.h>

#include <functional>
#include <string>
#include <vector>

#include "matcher/alignment.h"
#include "matcher/anchors.h"
#include "matcher/guided.h"
#include "matcher/keypoint_adjustment.h"
#include "matcher/refinement.h"
#include "matcher/sampling.h"
#include "sfm/keypoint_merging.h"

namespace rgm {
namespace {

template <typename Options>
struct Change {
  const char* field;
  std::function<void(Options*)> apply;
};

// Each change alone, from `base`: the fingerprint differs from base's (and
// from every other change's, so no two fields print alike).
template <typename Options>
void ExpectEachChangeChangesIt(const Options& base, const std::vector<Change<Options>>& changes) {
  const std::string reference = base.Fingerprint();
  std::vector<std::string> seen = {reference};
  for (const auto& change : changes) {
    Options changed = base;
    change.apply(&changed);
    const std::string fingerprint = changed.Fingerprint();
    EXPECT_NE(fingerprint, reference) << change.field << " does not change the fingerprint";
    for (const std::string& other : seen) {
      if (&other != &seen.front()) {
        EXPECT_NE(fingerprint, other) << change.field << " prints like another field";
      }
    }
    seen.push_back(fingerprint);
  }
}

TEST(Fingerprint, SamplingOptions) {
  EXPECT_EQ(sizeof(SamplingOptions), 72u) << "a field was added: add it to Fingerprint() and to this test";
  ExpectEachChangeChangesIt<SamplingOptions>(
      {}, {{"num_matches", [](auto* o) { o->num_matches = 4000; }},
           {"min_certainty", [](auto* o) { o->min_certainty = 0.3; }},
           {"certainty_saturation", [](auto* o) { o->certainty_saturation = 0.8; }},
           {"balanced", [](auto* o) { o->balanced = false; }},
           {"kde_bandwidth", [](auto* o) { o->kde_bandwidth = 0.2; }},
           {"expansion", [](auto* o) { o->expansion = 2; }},
           {"isolated_density", [](auto* o) { o->isolated_density = 5; }},
           {"kde_reference_points", [](auto* o) { o->kde_reference_points = 2048; }},
           {"lattice_step", [](auto* o) { o->lattice_step = 4; }},
           {"seed", [](auto* o) { o->seed = 1; }}});
}

TEST(Fingerprint, RefinementOptions) {
  EXPECT_EQ(sizeof(RefinementOptions), 112u) << "a field was added: add it to Fingerprint() and to this test";
  ExpectEachChangeChangesIt<RefinementOptions>(
      {}, {{"enabled", [](auto* o) { o->enabled = false; }},
           {"window", [](auto* o) { o->window = 15; }},
           {"levels", [](auto* o) { o->levels = 3; }},
           {"max_iterations", [](auto* o) { o->max_iterations = 8; }},
           {"epsilon", [](auto* o) { o->epsilon = 0.05; }},
           {"give_up_after", [](auto* o) { o->give_up_after = 5; }},
           {"give_up_ncc", [](auto* o) { o->give_up_ncc = 0.4; }},
           {"coarse_give_up_ncc", [](auto* o) { o->coarse_give_up_ncc = 0.2; }},
           {"affine", [](auto* o) { o->affine = false; }},
           {"max_fb_error", [](auto* o) { o->max_fb_error = 2; }},
           {"min_ncc", [](auto* o) { o->min_ncc = 0.7; }},
           {"min_eigenvalue", [](auto* o) { o->min_eigenvalue = 2; }},
           {"max_shift", [](auto* o) { o->max_shift = 6; }},
           {"keep_unrefined", [](auto* o) { o->keep_unrefined = true; }},
           {"unrefined_score_factor", [](auto* o) { o->unrefined_score_factor = 0.5; }}});
  RefinementOptions cache;
  cache.image_cache_mb = 64;  // a cache size: the same results
  EXPECT_EQ(cache.Fingerprint(), RefinementOptions().Fingerprint());
}

TEST(Fingerprint, AnchorOptions) {
  EXPECT_EQ(sizeof(AnchorOptions), 64u) << "a field was added: add it to Fingerprint() and to this test";
  ExpectEachChangeChangesIt<AnchorOptions>(
      {}, {{"max_keypoints", [](auto* o) { o->max_keypoints = 4000; }},
           {"quality_level", [](auto* o) { o->quality_level = 0.01; }},
           {"min_distance", [](auto* o) { o->min_distance = 5; }},
           {"block_size", [](auto* o) { o->block_size = 5; }},
           {"subpixel", [](auto* o) { o->subpixel = false; }},
           {"snap_radius", [](auto* o) { o->snap_radius = 2; }},
           {"scaled_snap", [](auto* o) { o->scaled_snap = true; }},
           {"min_certainty", [](auto* o) { o->min_certainty = 0.3; }},
           {"keep_unsnapped", [](auto* o) { o->keep_unsnapped = true; }}});
}

TEST(Fingerprint, GuidedAdjustmentAndMergeOptions) {
  EXPECT_EQ(sizeof(GuidedOptions), 24u) << "a field was added: add it to Fingerprint() and to this test";
  ExpectEachChangeChangesIt<GuidedOptions>({}, {{"enabled", [](auto* o) { o->enabled = false; }},
                                                {"rounds", [](auto* o) { o->rounds = 2; }},
                                                {"min_neighbours", [](auto* o) { o->min_neighbours = 8; }},
                                                {"neighbour_radius", [](auto* o) { o->neighbour_radius = 32; }}});
  EXPECT_EQ(sizeof(KeypointAdjustmentOptions), 40u) << "a field was added: add it to Fingerprint() and to this test";
  ExpectEachChangeChangesIt<KeypointAdjustmentOptions>(
      {}, {{"enabled", [](auto* o) { o->enabled = false; }},
           {"max_move", [](auto* o) { o->max_move = 2; }},
           {"max_match_error", [](auto* o) { o->max_match_error = 2; }},
           {"min_neighbours", [](auto* o) { o->min_neighbours = 8; }},
           {"neighbour_radius", [](auto* o) { o->neighbour_radius = 32; }}});
  EXPECT_EQ(sizeof(KeypointMergeOptions), 16u) << "a field was added: add it to Fingerprint() and to this test";
  ExpectEachChangeChangesIt<KeypointMergeOptions>({}, {{"cell_size", [](auto* o) { o->cell_size = 1; }},
                                                       {"max_keypoints", [](auto* o) { o->max_keypoints = 1000; }}});
}

TEST(Fingerprint, AlignmentOptions) {
  EXPECT_EQ(sizeof(AlignmentOptions), 152u) << "a field was added: add it to Fingerprint() and to this test";
  AlignmentOptions searching;
  searching.search = true;  // the search's own fields count only when it runs
  ExpectEachChangeChangesIt<AlignmentOptions>(
      searching, {{"enabled", [](auto* o) { o->enabled = false; }},
                  {"min_support", [](auto* o) { o->min_support = 50; }},
                  {"support_max_error", [](auto* o) { o->support_max_error = 2; }},
                  {"from_matches", [](auto* o) { o->from_matches = false; }},
                  {"features", [](auto* o) { o->features = AlignmentFeatures::kNone; }},
                  {"max_features", [](auto* o) { o->max_features = 3000; }},
                  {"feature_image_size", [](auto* o) { o->feature_image_size = 1000; }},
                  {"sift_contrast_threshold", [](auto* o) { o->sift_contrast_threshold = 0.04; }},
                  {"ratio", [](auto* o) { o->ratio = 0.7; }},
                  {"cross_check", [](auto* o) { o->cross_check = false; }},
                  {"min_inliers", [](auto* o) { o->min_inliers = 20; }},
                  {"ransac_error", [](auto* o) { o->ransac_error = 0.01; }},
                  {"max_hypotheses", [](auto* o) { o->max_hypotheses = 2; }},
                  {"max_scale", [](auto* o) { o->max_scale = 4; }},
                  {"min_scale_change", [](auto* o) { o->min_scale_change = 1.2; }},
                  {"min_rotation_deg", [](auto* o) { o->min_rotation_deg = 20; }},
                  {"min_seeds", [](auto* o) { o->min_seeds = 10; }},
                  {"seed_radius", [](auto* o) { o->seed_radius = 3; }},
                  {"seed_max_turn_spread", [](auto* o) { o->seed_max_turn_spread = 20; }},
                  {"grow_rounds", [](auto* o) { o->grow_rounds = 1; }},
                  {"grow_radius", [](auto* o) { o->grow_radius = 16; }},
                  {"search", [](auto* o) { o->search = false; }},
                  {"search_scales", [](auto* o) { o->search_scales = 3; }},
                  {"search_min_inliers", [](auto* o) { o->search_min_inliers = 10; }}});
}

}  // namespace
}  // namespace rgm
