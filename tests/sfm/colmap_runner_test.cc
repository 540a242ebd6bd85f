// The colmap runner against a stand-in binary that answers `help` and
// `mapper -h` as COLMAP 4.2 does: options reach it under the names it has,
// or not at all; the user's are checked under either version's name.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>

#include "db/database.h"
#include "pipeline/stages.h"
#include "sfm/colmap_runner.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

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

std::vector<std::string> Args(const std::map<std::string, std::string>& options) { return OptionArgs(options); }

TEST(ColmapRunner, OptionsTakeTheNamesOfTheBinaryAtHand) {
  testing::TempDir dir;
  ColmapOptions o;
  o.binary = FakeColmap4(dir);
  EXPECT_EQ(ColmapVersion(o), "4.2.1");
  const std::vector<std::string> args = {"--database_path", "db.db", "--Mapper.ba_global_images_ratio", "1.3",
                                         "--Mapper.ba_global_points_ratio", "1.3",
                                         "--Mapper.ba_min_num_residuals_for_multi_threading", "1000000000",
                                         "--Mapper.ba_local_max_refinements", "1",  // this binary has none
                                         "--Mapper.min_model_size", "3"};
  const std::vector<std::string> expected = {"--database_path", "db.db", "--Mapper.ba_global_frames_ratio", "1.3",
                                             "--Mapper.ba_global_points_ratio", "1.3",
                                             "--Mapper.ba_min_num_residuals_for_cpu_multi_threading", "1000000000",
                                             "--Mapper.min_model_size", "3"};
  EXPECT_EQ(ArgsForBinary(o, "mapper", args), expected);
}

// The same stand-in, logging each call's arguments to `calls`.
std::string CountingColmap4(const testing::TempDir& dir, const std::string& calls) {
  const std::string inner = FakeColmap4(dir);
  const std::string path = dir.File("colmap-counting-4");
  std::ofstream out(path);
  out << "#!/bin/sh\necho \"$*\" >> '" << calls << "'\nexec '" << inner << "' \"$@\"\n";
  out.close();
  chmod(path.c_str(), 0755);
  return path;
}

// The lines CountingColmap4 wrote to `calls`, sorted.
std::vector<std::string> SortedCalls(const std::string& calls) {
  std::ifstream in(calls);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  std::sort(lines.begin(), lines.end());
  return lines;
}

TEST(ColmapRunner, HelpAskedAheadIsAskedOnce) {
  testing::TempDir dir;
  const std::string calls = dir.File("calls.txt");
  ColmapOptions o;
  o.binary = CountingColmap4(dir, calls);
  const auto logged = [&] { return SortedCalls(calls); };
  const std::vector<std::string> both = {"help", "mapper -h"};
  PrefetchColmapHelp(o, {"mapper"});
  // Both asked in the background, before anything wants them.
  for (int k = 0; k < 500 && logged() != both; ++k) usleep(10000);
  EXPECT_EQ(logged(), both);
  EXPECT_EQ(ColmapVersion(o), "4.2.1");
  EXPECT_EQ(ColmapOptionNames(o, "mapper").count("Mapper.ba_global_frames_ratio"), 1u);
  PrefetchColmapHelp(o, {"mapper"});
  EXPECT_EQ(ColmapOptionNames(o, "mapper").count("Mapper.min_model_size"), 1u);
  EXPECT_EQ(logged(), both);  // each once
  ColmapOptions missing;
  missing.binary = dir.File("no-colmap-here");
  PrefetchColmapHelp(missing, {"mapper"});  // nothing: the run's own checks name the missing binary
  EXPECT_THROW(ColmapVersion(missing), UserError);
}

// What the map stage asks ahead follows its type: the global path runs
// point_triangulator, not mapper (COLMAP 4.2 takes 0.12 s for each -h here).
TEST(ColmapRunner, TheMapStageAsksAheadWhatItsTypeRuns) {
  const auto asked = [](MapperType type, bool bundle_adjust, size_t expected) {
    testing::TempDir dir;
    const std::string calls = dir.File("calls.txt");
    MapStageOptions o;
    o.type = type;
    o.bundle_adjust = bundle_adjust;
    o.colmap.binary = CountingColmap4(dir, calls);
    PrefetchMapStageHelp(o);
    std::vector<std::string> lines = SortedCalls(calls);
    for (int k = 0; k < 500 && lines.size() < expected; ++k) {
      usleep(10000);
      lines = SortedCalls(calls);
    }
    return lines;
  };
  EXPECT_EQ(asked(MapperType::kGlobal, false, 2), (std::vector<std::string>{"help", "point_triangulator -h"}));
  EXPECT_EQ(asked(MapperType::kIncremental, false, 2), (std::vector<std::string>{"help", "mapper -h"}));
  EXPECT_EQ(asked(MapperType::kGlobal, true, 3),
            (std::vector<std::string>{"bundle_adjuster -h", "help", "point_triangulator -h"}));
}

TEST(ColmapRunner, TheUsersOptionsAreCheckedUnderEitherVersionsName) {
  testing::TempDir dir;
  ColmapOptions o;
  o.binary = FakeColmap4(dir);
  o.mapper_options = {{"Mapper.ba_global_images_ratio", "1.7"}};  // 3.8's name, 4.2 has it renamed
  EXPECT_NO_THROW(o.Check("mapper"));
  o.mapper_options = {{"Mapper.ba_global_image_ratio", "1.7"}};  // a typo
  try {
    o.Check("mapper");
    FAIL() << "a mistyped option was accepted";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find("--Mapper.ba_global_image_ratio"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("COLMAP 4.2.1"), std::string::npos) << e.what();
  }
  EXPECT_EQ(OtherVersionName("Mapper.ba_global_frames_ratio"), "Mapper.ba_global_images_ratio");
  EXPECT_EQ(OtherVersionName("Mapper.min_model_size"), "");
}

// Between runs (rgm processes) colmap's help is kept on disk under the
// binary's identity: a second run asks nothing, a changed binary is asked
// again, and with the cache turned off every run asks.
TEST(ColmapRunner, HelpIsKeptBetweenRunsUntilTheBinaryChanges) {
  testing::TempDir dir;
  const std::string calls = dir.File("calls.txt");
  const std::string binary = CountingColmap4(dir, calls);
  const auto run = [&](const std::string& cache, int k) {
    const std::string db = dir.File("db" + std::to_string(k) + ".db");
    const auto r = testing::RunCommand("RGM_CACHE_DIR='" + cache + "' " + std::string(RGM_BINARY) +
                                       " database_creator --database_path " + db + " --colmap_path " + binary);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return Database(db).schema().version;
  };
  const auto helps = [&] {
    const std::vector<std::string> lines = SortedCalls(calls);
    return std::count(lines.begin(), lines.end(), "help");
  };
  const std::string cache = dir.File("cache");
  EXPECT_EQ(run(cache, 1), SchemaVersion::k42);
  EXPECT_EQ(helps(), 1);
  EXPECT_EQ(run(cache, 2), SchemaVersion::k42);
  EXPECT_EQ(helps(), 1) << "the second run asked colmap again";
  // The colmap the wrapper runs (named in it by absolute path) replaced by a 3.10.
  std::ofstream inner(dir.File("colmap-fake-4"));
  inner << "#!/bin/sh\nif [ \"$1\" = help ]; then echo 'COLMAP 3.10 (Commit Unknown on Unknown without GPU support)'; "
           "exit 0; fi\nexit 1\n";
  inner.close();
  EXPECT_EQ(run(cache, 3), SchemaVersion::k310);
  EXPECT_EQ(helps(), 2);
  EXPECT_EQ(run("", 4), SchemaVersion::k310);  // RGM_CACHE_DIR set and empty: nothing kept
  EXPECT_EQ(run("", 5), SchemaVersion::k310);
  EXPECT_EQ(helps(), 4);
}

TEST(ColmapRunner, Colmap38KeepsItsOwnNames) {
  ColmapOptions o;  // Debian 12's colmap 3.8 on PATH
  EXPECT_EQ(ColmapVersion(o), "3.8");
  const auto args = Args({{"Mapper.ba_global_images_ratio", "1.3"}, {"Mapper.ba_local_max_refinements", "1"}});
  EXPECT_EQ(ArgsForBinary(o, "mapper", args), args);
  // and a 4.x name given to 3.8 goes under its 3.8 name
  EXPECT_EQ(ArgsForBinary(o, "mapper", Args({{"Mapper.ba_global_frames_ratio", "1.3"}})),
            Args({{"Mapper.ba_global_images_ratio", "1.3"}}));
}

}  // namespace
}  // namespace rgm
