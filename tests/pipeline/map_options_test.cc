// The options rgm passes to colmap mapper: its measured defaults where the
// user gave none, the user's where given, and the ones that depend on the
// collection's size on either side of their limit.
#include <gtest/gtest.h>

#include <string>

#include "db/database.h"
#include "pipeline/stages.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

// A database of `n` images of one camera (no keypoints: only the count matters).
std::string DatabaseOf(const testing::TempDir& dir, int n) {
  const std::string path = dir.File("images" + std::to_string(n) + ".db");
  Database db(path);
  Camera camera;
  camera.width = 640;
  camera.height = 480;
  camera.params = {500, 320, 240, 0};
  const int64_t id = db.WriteCamera(camera);
  for (int i = 0; i < n; ++i) db.WriteImage({-1, "image" + std::to_string(i) + ".png", id});
  return path;
}

TEST(MapperOptions, DefaultsFollowTheCollectionsSizeAndGivenOptionsWin) {
  testing::TempDir dir;
  const auto small = MapperOptionsFor(DatabaseOf(dir, 8), {});
  EXPECT_EQ(small.at("Mapper.min_model_size"), "4");
  EXPECT_EQ(small.at("Mapper.ba_global_images_ratio"), "1.3");
  EXPECT_EQ(small.at("Mapper.ba_global_points_ratio"), "1.3");
  EXPECT_EQ(small.at("Mapper.ba_local_max_refinements"), "1");
  EXPECT_EQ(small.count("Mapper.ba_global_function_tolerance"), 0u);  // colmap's 0 (docs/history/BENCHMARKS-sessions-1-26.md)
  EXPECT_EQ(small.at("Mapper.ba_min_num_residuals_for_multi_threading"), "1000000000");  // one thread
  EXPECT_EQ(small.at("Mapper.ba_local_max_num_iterations"), "10");

  const auto under = MapperOptionsFor(DatabaseOf(dir, 99), {});
  EXPECT_EQ(under.count("Mapper.min_model_size"), 0u);  // colmap's 10
  EXPECT_EQ(under.at("Mapper.ba_global_images_ratio"), "1.3");
  EXPECT_EQ(under.count("Mapper.ba_min_num_residuals_for_multi_threading"), 1u);
  EXPECT_EQ(under.at("Mapper.ba_local_max_num_iterations"), "10");
  const auto at = MapperOptionsFor(DatabaseOf(dir, 100), {});
  EXPECT_EQ(at.at("Mapper.ba_global_images_ratio"), "2.0");
  EXPECT_EQ(at.at("Mapper.ba_global_points_ratio"), "2.0");
  EXPECT_EQ(at.count("Mapper.ba_min_num_residuals_for_multi_threading"), 0u);  // colmap's threads
  EXPECT_EQ(at.count("Mapper.ba_local_max_num_iterations"), 0u);             // colmap's iterations

  const auto given = MapperOptionsFor(DatabaseOf(dir, 101), {{"Mapper.ba_global_images_ratio", "1.1"},
                                                             {"Mapper.ba_local_max_refinements", "2"},
                                                             {"Mapper.min_model_size", "2"}});
  EXPECT_EQ(given.at("Mapper.ba_global_images_ratio"), "1.1");
  EXPECT_EQ(given.at("Mapper.ba_global_points_ratio"), "2.0");  // not given: the default
  EXPECT_EQ(given.at("Mapper.ba_local_max_refinements"), "2");
  EXPECT_EQ(given.at("Mapper.min_model_size"), "2");
  const auto given_small =
      MapperOptionsFor(DatabaseOf(dir, 9), {{"Mapper.ba_min_num_residuals_for_multi_threading", "50000"},
                                            {"Mapper.ba_local_max_num_iterations", "25"}});
  EXPECT_EQ(given_small.at("Mapper.ba_min_num_residuals_for_multi_threading"), "50000");
  EXPECT_EQ(given_small.at("Mapper.ba_local_max_num_iterations"), "25");
}

}  // namespace
}  // namespace rgm
