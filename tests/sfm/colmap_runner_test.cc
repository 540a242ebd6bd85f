// The colmap runner against a stand-in binary that answers `help` and
// `mapper -h` as COLMAP 4.2 does: rgm's defaults reach it under the names it
// has, or not at all; the user's options are left as given.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>

#include "sfm/colmap_runner.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

std::string FakeColmap4(const testing::TempDir& dir) {
  const std::string path = dir.File("colmap-fake-4");
  std::ofstream out(path);
  out << "#!/bin/sh\n"
         "if [ \"$1\" = help ]; then echo 'COLMAP 4.2.1 (Commit Unknown on Unknown without GPU support)'; exit 0; fi\n"
         "if [ \"$1\" = mapper ] && [ \"$2\" = -h ]; then\n"
         "  printf '  -h [ --help ] \\n  --database_path arg\\n  --Mapper.min_model_size arg (=10)\\n"
         "  --Mapper.ba_global_frames_ratio arg (=1.1)\\n  --Mapper.ba_global_points_ratio arg (=1.1)\\n"
         "  --Mapper.ba_min_num_residuals_for_cpu_multi_threading arg (=50000)\\n'\n"
         "  exit 0\nfi\nexit 1\n";
  out.close();
  chmod(path.c_str(), 0755);
  return path;
}

TEST(ColmapRunner, DefaultsTakeTheNamesOfTheBinaryAtHand) {
  testing::TempDir dir;
  ColmapOptions o;
  o.binary = FakeColmap4(dir);
  EXPECT_EQ(ColmapVersion(o), "4.2.1");
  const std::map<std::string, std::string> defaults = {
      {"Mapper.ba_global_images_ratio", "1.3"},
      {"Mapper.ba_global_points_ratio", "1.3"},
      {"Mapper.ba_min_num_residuals_for_multi_threading", "1000000000"},
      {"Mapper.ba_local_max_refinements", "1"},  // pretend this binary has none
      {"Mapper.min_model_size", "3"}};
  const std::map<std::string, std::string> given = {{"Mapper.min_model_size", "5"}};
  const auto out = DefaultsForBinary(o, "mapper", defaults, given);
  const std::map<std::string, std::string> expected = {
      {"Mapper.ba_global_frames_ratio", "1.3"},
      {"Mapper.ba_global_points_ratio", "1.3"},
      {"Mapper.ba_min_num_residuals_for_cpu_multi_threading", "1000000000"}};
  EXPECT_EQ(out, expected);  // the unknown one left out, the given one not overridden
}

TEST(ColmapRunner, TheUsersNewNameWinsOverARenamedDefault) {
  testing::TempDir dir;
  ColmapOptions o;
  o.binary = FakeColmap4(dir);
  const auto out = DefaultsForBinary(o, "mapper", {{"Mapper.ba_global_images_ratio", "1.3"}},
                                     {{"Mapper.ba_global_frames_ratio", "1.7"}});
  EXPECT_TRUE(out.empty());
}

TEST(ColmapRunner, Colmap38KeepsItsOwnNames) {
  ColmapOptions o;  // Debian 12's colmap 3.8 on PATH
  EXPECT_EQ(ColmapVersion(o), "3.8");
  const std::map<std::string, std::string> defaults = {{"Mapper.ba_global_images_ratio", "1.3"},
                                                       {"Mapper.ba_local_max_refinements", "1"}};
  EXPECT_EQ(DefaultsForBinary(o, "mapper", defaults, {}), defaults);
}

}  // namespace
}  // namespace rgm
