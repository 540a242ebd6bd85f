// scripts/slurm/reconstruct.sh on a real single-node Slurm started for the
// test (tests/slurm/single_node.sh: munged, slurmctld, slurmd on localhost):
// database job, a job array of 3 matching shards, then merge + verify + map.
// Skipped, saying why, only where Slurm cannot start.
#include <gtest/gtest.h>

#include <filesystem>

#include "sfm/model_io.h"
#include "tests/support/test_scene.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

TEST(Slurm, ThreeShardJobArrayReconstructsOnASingleNodeCluster) {
  testing::TempDir dir;
  const std::string images = dir.File("images"), ws = dir.File("workspace");
  testing::RenderDataset(TestScene(5), ArcCameras(6, 256, 192, 5.0, 50.0, 1.0), images);
  const std::string root = RGM_SOURCE_DIR;
  const auto r = testing::RunCommand(root + "/tests/slurm/single_node.sh " + root + "/tests/slurm/reconstruct_test.sh " +
                                     images + " " + ws + " " + RGM_BINARY + " " + root + "/models/rgm_small.rgmw");
  if (r.exit_code == 77) GTEST_SKIP() << r.output;
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("matching job array"), std::string::npos) << r.output;
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(std::filesystem::exists(ws + "/database.db.shard-" + std::to_string(i) + "-of-3")) << i;
  }
  const Model model = ReadModel(ws + "/sparse/0");
  EXPECT_EQ(model.images.size(), 6u) << r.output;
}

}  // namespace
}  // namespace rgm
