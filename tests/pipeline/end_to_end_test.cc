// The pipeline after the network on a rendered scene whose correspondences
// are true by construction: merging, verification and the real colmap
// mapper must recover the true cameras.
#include <gtest/gtest.h>

#include <filesystem>

#include "pipeline/stages.h"
#include "sfm/metrics.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

TEST(EndToEnd, SyntheticSceneRegistersEveryImageAccurately) {
  testing::TempDir dir;
  const std::string images = dir.File("images");
  const Scene scene = TestScene(7);
  const auto cameras = ArcCameras(12, 480, 360, 5.0, 100.0, 1.0);
  const testing::SyntheticDataset data = testing::RenderDataset(scene, cameras, images);

  const std::string db_path = dir.File("database.db");
  {
    Database db(db_path);
    ImageReaderOptions reader;
    reader.single_camera = true;
    const ImportStats imported = ImportImages(db, images, reader);
    ASSERT_EQ(imported.images_added, 12);
    ASSERT_EQ(imported.cameras_added, 1);

    testing::GroundTruthMatcher matcher(&data);
    MatchStageOptions match;
    match.sampling.num_matches = 6000;
    const MatchStats ms = RunMatchStage(db, images, matcher, match);
    EXPECT_EQ(ms.pairs_matched, 66);
    std::printf("cell %.1f: mean snap %.3f px, consistent tracks %.2f\n", match.tracks.cell_size, ms.mean_snap_distance,
                ms.mean_track_length);

    VerifyStageOptions verify;
    const VerifyStats vs = RunVerifyStage(db, verify);
    EXPECT_EQ(vs.pairs_verified, 66);
    EXPECT_EQ(vs.configs.count(kDegenerate) ? vs.configs.at(kDegenerate) : 0, 0);
  }
  MapStageOptions map;
  map.colmap.log_path = dir.File("colmap.log");
  const MapStats mapped = RunMapStage(db_path, images, dir.path(), map);
  ASSERT_EQ(mapped.summary.num_images, 12);
  EXPECT_GT(mapped.summary.mean_track_length, 3.0);
  EXPECT_LT(mapped.summary.mean_reprojection_error, 1.0);

  const Model model = ReadModel(dir.File("sparse/0"));
  const AbsoluteErrors errors = CompareToGroundTruth(model, data.ground_truth);
  ASSERT_EQ(errors.registered, 12);
  for (size_t i = 0; i < errors.rotation_deg.size(); ++i) {
    EXPECT_LT(errors.rotation_deg[i], 0.5) << "image " << i;
    EXPECT_LT(errors.centre_error[i], 0.01 * errors.scene_size) << "image " << i;
  }
}

}  // namespace
}  // namespace rgm
