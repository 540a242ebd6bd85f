// Sharded matching for batch runs: `rgm match --Shard.index I --Shard.count
// N` matches its share of the pairs into its own file, `rgm merge_shards`
// checks and joins them. The merged database equals a single `rgm match`
// row for row; a shard killed mid-way resumes; bad merges touch nothing.
#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "tests/support/test_scene.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

int64_t RowsIn(const std::string& path, const char* table) {
  sqlite3* db = nullptr;
  int64_t n = -1;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_busy_timeout(db, 1000);
    sqlite3_stmt* s = nullptr;
    const std::string sql = std::string("SELECT COUNT(*) FROM ") + table + ";";
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW) {
      n = sqlite3_column_int64(s, 0);
    }
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  return n;
}

class Shards : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    images_ = dir_->File("images");
    // 6 views: 15 pairs, 5 per shard with 3 shards.
    testing::RenderDataset(TestScene(5), ArcCameras(6, 256, 192, 5.0, 50.0, 1.0), images_);
  }
  static void TearDownTestSuite() { delete dir_; }

  // A database with the images and nothing else.
  static std::string NewDatabase(const std::string& name) {
    const std::string db = dir_->File(name);
    const auto r = testing::RunRgm("database_creator --database_path " + db + " --image_path " + images_);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return db;
  }
  static std::string Matching(const std::string& db, const std::string& extra = "", int threads = 1,
                              const std::string& model = std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw") {
    return " --database_path " + db + " --image_path " + images_ + " --Matcher.weights_path " + model +
           " --Matcher.max_image_size 128 --Matcher.threads " + std::to_string(threads) + " " + extra;
  }
  // rgm as run on a node whose CPU has bfloat16 (1) or not (0).
  static testing::CommandResult RunOnCpu(int bfloat16, const std::string& arguments) {
    return testing::RunCommand("RGM_CPU_BFLOAT16=" + std::to_string(bfloat16) + " " + RGM_BINARY + " " + arguments);
  }
  static std::string ShardPaths(const std::string& db, int n) {
    std::string paths;
    for (int i = 0; i < n; ++i) paths += (i ? "," : "") + db + ".shard-" + std::to_string(i) + "-of-" + std::to_string(n);
    return paths;
  }

  static testing::TempDir* dir_;
  static std::string images_;
};
testing::TempDir* Shards::dir_ = nullptr;
std::string Shards::images_;

TEST_F(Shards, ThreeShardsMergedGiveTheDatabaseOfOneRun) {
  const std::string single = NewDatabase("single.db");
  auto r = testing::RunRgm("match" + Matching(single));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ASSERT_EQ(testing::RunRgm("verify --database_path " + single).exit_code, 0);

  const std::string sharded = NewDatabase("sharded.db");
  const std::string before = testing::DumpDatabase(sharded);
  for (int i = 0; i < 3; ++i) {
    r = testing::RunRgm("match" + Matching(sharded, "--Shard.index " + std::to_string(i) + " --Shard.count 3"));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("shard " + std::to_string(i) + " of 3: 5 of 15 pairs"), std::string::npos) << r.output;
  }
  // The shards wrote only their files.
  EXPECT_EQ(testing::DumpDatabase(sharded), before);
  // A folder of shards works as a list does.
  const std::string folder = dir_->File("shard_folder");
  fs::create_directories(folder);
  for (int i = 0; i < 3; ++i) {
    const std::string name = "sharded.db.shard-" + std::to_string(i) + "-of-3";
    fs::copy_file(dir_->File(name), folder + "/" + name);
  }
  r = testing::RunRgm("merge_shards" + Matching(sharded, "--shard_paths " + folder));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("merged 15 pairs from 3 shards"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("resuming: 15 of 15 pairs already matched"), std::string::npos)
      << "the merge must not match: " << r.output;
  ASSERT_EQ(testing::RunRgm("verify --database_path " + sharded).exit_code, 0);
  const std::string a = testing::DumpDatabase(sharded), b = testing::DumpDatabase(single);
  if (a != b) {
    // Which table differs (the dumps are long).
    for (const char* table : {"# keypoints", "# matches", "# two_view_geometries"}) {
      const auto section = [&](const std::string& d) {
        const size_t at = d.find(table), end = d.find("\n# ", at + 1);
        return d.substr(at, end == std::string::npos ? std::string::npos : end - at);
      };
      EXPECT_EQ(section(a) == section(b), true) << table << " differ from the single run";
    }
  }
  EXPECT_TRUE(a == b) << "the merged database differs from the single run's";
}

TEST_F(Shards, BadMergesFailClearlyAndLeaveTheDatabaseUntouched) {
  const std::string db = NewDatabase("bad.db");
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(testing::RunRgm("match" + Matching(db, "--Shard.index " + std::to_string(i) + " --Shard.count 3")).exit_code, 0);
  }
  // Shard 1 again, with other settings, under another name.
  const std::string other = dir_->File("other-settings.shard-1-of-3");
  ASSERT_EQ(testing::RunRgm("match" + Matching(db, "--Shard.index 1 --Shard.count 3 --Anchors.max_keypoints 500 "
                                                   "--Shard.path " + other))
                .exit_code,
            0);
  const std::string before = testing::DumpDatabase(db);
  const std::string s0 = db + ".shard-0-of-3", s1 = db + ".shard-1-of-3", s2 = db + ".shard-2-of-3";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {s0 + "," + s1, "is shard 0 of 3, but 2 shard files were given"},
      {s0 + "," + s0 + "," + s2, "is shard 0 of 3 again"},
      {s0 + "," + other + "," + s2, "was matched with other settings than this merge"},
      {s0 + "," + s1 + "," + dir_->File("nothere.shard-2-of-3"), "shard file does not exist"},
  };
  for (const auto& [paths, message] : cases) {
    const auto r = testing::RunRgm("merge_shards" + Matching(db, "--shard_paths " + paths));
    EXPECT_NE(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find(message), std::string::npos) << "expected '" << message << "' in: " << r.output;
    EXPECT_EQ(testing::DumpDatabase(db), before) << paths;
  }
  // The merge's own settings must be the shards' too.
  const auto r = testing::RunRgm("merge_shards" + Matching(db, "--Anchors.max_keypoints 500 --shard_paths " +
                                                                   ShardPaths(db, 3)));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("was matched with other settings"), std::string::npos) << r.output;
  EXPECT_EQ(testing::DumpDatabase(db), before);
}

TEST_F(Shards, AShardKilledMidwayResumesAndTheMergeIsUnchanged) {
  const std::string single = NewDatabase("single_k.db");
  ASSERT_EQ(testing::RunRgm("match" + Matching(single)).exit_code, 0);
  const std::string db = NewDatabase("killed.db");
  ASSERT_EQ(testing::RunRgm("match" + Matching(db, "--Shard.index 0 --Shard.count 2")).exit_code, 0);
  // Shard 1 (7 of the 15 pairs) killed with SIGKILL once its first pair is in its file.
  const std::string shard1 = db + ".shard-1-of-2";
  const std::vector<std::string> args = {"match", "--database_path", db, "--image_path", images_,
                                   "--Matcher.weights_path", std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw",
                                   "--Matcher.max_image_size", "128", "--Matcher.threads", "1", "--Shard.index", "1",
                                   "--Shard.count", "2"};
  const std::string log = dir_->File("killed_shard.log");
  const pid_t pid = testing::SpawnRgm(args, log);
  ASSERT_GE(pid, 0);
  int status = 0;
  bool finished = false;
  const auto start = std::chrono::steady_clock::now();
  while (!finished && RowsIn(shard1, "pair_matches") < 1 &&
         std::chrono::steady_clock::now() - start < std::chrono::seconds(120)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    finished = waitpid(pid, &status, WNOHANG) == pid;
  }
  ASSERT_FALSE(finished) << "the shard ended before it could be killed";
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  const int64_t kept = RowsIn(shard1, "pair_matches");
  ASSERT_GE(kept, 1);
  ASSERT_LT(kept, 7) << "killed too late to test resuming";
  const std::string before = testing::DumpDatabase(db);
  auto r = testing::RunRgm("merge_shards" + Matching(db, "--shard_paths " + ShardPaths(db, 2)));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("is not complete"), std::string::npos) << r.output;
  EXPECT_EQ(testing::DumpDatabase(db), before);
  // Resubmitted, it resumes from what it kept.
  r = testing::RunRgm("match" + Matching(db, "--Shard.index 1 --Shard.count 2"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("resuming: " + std::to_string(kept) + " of 7 pairs already matched"), std::string::npos)
      << r.output;
  r = testing::RunRgm("merge_shards" + Matching(db, "--shard_paths " + ShardPaths(db, 2)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(testing::DumpDatabase(db), testing::DumpDatabase(single));
}

// A Slurm array lands its tasks on nodes with other core counts and CPUs with
// and without bfloat16: the first shard records its precision, the others and
// the merge adopt it, and threads never enter the settings.
TEST_F(Shards, ShardsOfNodesWithOtherCoresAndCpusMergeIntoTheSingleRunsDatabase) {
  const std::string single = NewDatabase("single_mixed.db");
  auto r = RunOnCpu(1, "match" + Matching(single));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ASSERT_EQ(testing::RunRgm("verify --database_path " + single).exit_code, 0);
  const std::string db = NewDatabase("mixed.db");
  const int cpus[3] = {1, 0, 0}, threads[3] = {1, 2, 1};
  for (int i = 0; i < 3; ++i) {
    r = RunOnCpu(cpus[i], "match" + Matching(db, "--Shard.index " + std::to_string(i) + " --Shard.count 3", threads[i]));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    if (i > 0) {
      // bfloat16 or mixed, by the first node's processor (precision.h).
      EXPECT_TRUE(r.output.find("precision: bfloat16, as this workspace's first run recorded") != std::string::npos ||
                  r.output.find("precision: mixed, as this workspace's first run recorded") != std::string::npos)
          << r.output;
    }
  }
  r = RunOnCpu(0, "merge_shards" + Matching(db, "--shard_paths " + ShardPaths(db, 3), 2));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("resuming: 15 of 15 pairs already matched"), std::string::npos) << r.output;
  ASSERT_EQ(testing::RunRgm("verify --database_path " + db).exit_code, 0);
  EXPECT_TRUE(testing::DumpDatabase(db) == testing::DumpDatabase(single)) << "the merged database differs";
  // A precision chosen against the record is kept, and said.
  r = testing::RunRgm("match" + Matching(db, "--Shard.index 0 --Shard.count 3 --Matcher.precision float32 "
                                              "--Shard.path " + dir_->File("float32.shard-0-of-3")));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(r.output.find("this workspace's matches were made in bfloat16") != std::string::npos ||
              r.output.find("this workspace's matches were made in mixed") != std::string::npos)
      << r.output;
}

// A finished workspace rerun with another thread count, from a copy of the
// model at another path, or with a cache that rgm wrote before fingerprints
// (its rows keyed by the model's path and the thread count) matches nothing again.
TEST_F(Shards, AFinishedWorkspaceRerunElsewhereMatchesNothingAgain) {
  const std::string db = NewDatabase("moved.db");
  const auto first = testing::RunRgm("match" + Matching(db));
  ASSERT_EQ(first.exit_code, 0) << first.output;
  const std::string done = testing::DumpDatabase(db);
  const std::string copy = dir_->File("other_checkout/models/rgm_small.rgmw");
  fs::create_directories(fs::path(copy).parent_path());
  fs::copy_file(std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw", copy, fs::copy_options::overwrite_existing);
  auto r = testing::RunRgm("match" + Matching(db, "", 2, copy));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("matching already complete for these settings"), std::string::npos) << r.output;
  EXPECT_EQ(testing::DumpDatabase(db), done);

  // The cache as the old rgm wrote it: the matcher's description (path,
  // threads) in place of its fingerprint, in every row and record.
  const size_t at = first.output.find("matcher: RGM ");
  ASSERT_NE(at, std::string::npos) << first.output;
  std::string described = first.output.substr(at + 9, first.output.find('\n', at) - at - 9);
  const size_t threads = described.rfind(", CPU ");
  ASSERT_NE(threads, std::string::npos) << described;
  described = described.substr(0, threads) + ", CPU 7 threads";
  const std::string shipped = std::string(RGM_SOURCE_DIR) + "/models/rgm_small.rgmw";
  const size_t path = described.find(shipped);
  ASSERT_NE(path, std::string::npos) << described;
  described.replace(path, shipped.size(), "/home/someone/rgm/models/rgm_small.rgmw");
  sqlite3* cache = nullptr;
  ASSERT_EQ(sqlite3_open((db + ".rgm-cache").c_str(), &cache), SQLITE_OK);
  for (const char* sql : {"UPDATE pair_matches SET settings = ?1 || substr(settings, instr(settings, ' | '));",
                          "UPDATE state SET value = ?1 || substr(value, instr(value, ' | ')) WHERE key IN "
                          "('merged', 'merged_settings', 'merging');"}) {
    sqlite3_stmt* s = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(cache, sql, -1, &s, nullptr), SQLITE_OK) << sqlite3_errmsg(cache);
    sqlite3_bind_text(s, 1, described.c_str(), -1, SQLITE_TRANSIENT);
    EXPECT_EQ(sqlite3_step(s), SQLITE_DONE) << sqlite3_errmsg(cache);
    sqlite3_finalize(s);
  }
  sqlite3_close(cache);
  r = testing::RunRgm("match" + Matching(db));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("matching already complete for these settings"), std::string::npos) << r.output;
  // Its rows serve a run that writes the keypoints again, too.
  r = testing::RunRgm("match" + Matching(db, "--overwrite_keypoints 1", 2));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("resuming: 15 of 15 pairs already matched"), std::string::npos) << r.output;
  EXPECT_EQ(testing::DumpDatabase(db), done);
  // Other settings still match again.
  r = testing::RunRgm("match" + Matching(db, "--overwrite_keypoints 1 --Matcher.max_image_size 96"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output.find("resuming:"), std::string::npos) << r.output;
}

// --dense_store_path keeps the flows; everything else (the model's
// calibrated threshold, features for retrieval) comes from the real matcher:
// the database is the one a run without it makes.
TEST_F(Shards, DenseStoreWithRetrievalPairingMakesTheDatabaseOfARunWithoutIt) {
  const std::string plain = NewDatabase("retrieval_plain.db"), stored = NewDatabase("retrieval_stored.db");
  const std::string retrieval = "--match_type retrieval --Retrieval.num_neighbors 3 ";
  auto r = testing::RunRgm("match" + Matching(plain, retrieval));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = testing::RunRgm("match" + Matching(stored, retrieval + "--dense_store_path " + dir_->File("dense_store")));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find(" 0 dense matches reused"), std::string::npos) << r.output;
  EXPECT_TRUE(testing::DumpDatabase(plain) == testing::DumpDatabase(stored)) << "the store changed the matches";
  // A second database from the stored flows alone: the same again.
  const std::string reused = NewDatabase("retrieval_reused.db");
  r = testing::RunRgm("match" + Matching(reused, retrieval + "--dense_store_path " + dir_->File("dense_store")));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output.find(" 0 dense matches reused"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(" dense matches reused"), std::string::npos) << r.output;
  EXPECT_TRUE(testing::DumpDatabase(reused) == testing::DumpDatabase(plain)) << "the stored flows gave other matches";
}

}  // namespace
}  // namespace rgm
