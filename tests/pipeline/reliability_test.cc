// kill -9 at random moments of `rgm reconstruct` (matching, verification,
// mapping), each followed by a rerun: the workspace stays consistent and the
// final database is the one an uninterrupted run writes, byte for byte.
#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <thread>

#include "sfm/model_io.h"
#include "tests/support/test_scene.h"
#include "tests/support/ground_truth_matcher.h"
#include "tests/support/test_util.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

// Opened read-write as any next user opens it: a transaction cut off by the
// kill leaves a hot journal, which SQLite rolls back on that first open (a
// read-only connection cannot, and answers SQLITE_BUSY). The busy timeout
// covers a colmap child that is still dying of its PR_SET_PDEATHSIG.
std::string IntegrityCheck(const std::string& path) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
    sqlite3_close(db);
    return "cannot open";
  }
  sqlite3_busy_timeout(db, 5000);
  sqlite3_stmt* s = nullptr;
  std::string result;
  if (sqlite3_prepare_v2(db, "PRAGMA integrity_check;", -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW) {
    result = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
  } else {
    result = std::string("no answer: ") + sqlite3_errmsg(db);
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return result;
}

// The stage a log reached: the last "==> [k/4] name" banner.
std::string StageReached(const std::string& log_path) {
  std::ifstream in(log_path);
  std::string line, stage = "start-up";
  while (std::getline(in, line)) {
    const auto at = line.find("==> [");
    if (at != std::string::npos) stage = line.substr(line.find("] ", at) + 2);
  }
  return stage;
}

TEST(Reliability, KilledAtRandomMomentsTheRerunsEndWithTheUninterruptedDatabase) {
  testing::TempDir dir;
  const std::string images = dir.File("images");
  testing::RenderDataset(TestScene(11), ArcCameras(7, 320, 240, 5.0, 60.0, 1.0), images);
  const std::vector<std::string> args = {"reconstruct",         "--image_path", images,
                                         "--Matcher.max_image_size", "192", "--Mapper.min_model_size", "3",
                                         "--Matcher.threads",   "1"};
  const auto command_line = [&](const std::string& ws) {
    std::string line;
    for (const auto& a : args) line += a + " ";
    return line + "--workspace_path " + ws;
  };
  // The uninterrupted run.
  const auto ref = testing::RunRgm(command_line(dir.File("straight")));
  ASSERT_EQ(ref.exit_code, 0) << ref.output;
  const Model straight_model = ReadModel(dir.File("straight/sparse/0"));
  ASSERT_GE(straight_model.images.size(), 3u);

  // Killed again and again in one workspace, each run resuming the last.
  const std::string ws = dir.File("killed");
  // Each run is killed at a random moment after the banner of a chosen
  // stage: 5 in matching, 2 in verification, 5 in mapping (a run that
  // finishes first is not killed; the next one resumes it).
  std::mt19937 rng(20261216);
  const std::vector<std::pair<std::string, double>> targets = {
      {"match", 1.5}, {"match", 1.5}, {"match", 1.5}, {"match", 1.5}, {"match", 1.5}, {"verify", 0.05},
      {"verify", 0.05}, {"map", 1.0}, {"map", 1.0}, {"map", 1.0}, {"map", 1.0}, {"map", 1.0}};
  std::map<std::string, int> stages;
  int kills = 0;
  for (size_t k = 0; k < targets.size(); ++k) {
    const auto& [target, window] = targets[k];
    const std::string log = dir.File("run" + std::to_string(k) + ".log");
    std::vector<std::string> run_args = args;
    run_args.push_back("--workspace_path");
    run_args.push_back(ws);
    const pid_t pid = testing::SpawnRgm(run_args, log);
    ASSERT_GE(pid, 0);
    int status = 0;
    bool finished = false;
    const auto poll = [&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      finished = waitpid(pid, &status, WNOHANG) == pid;
    };
    while (!finished && StageReached(log) != target) poll();
    const double delay = std::uniform_real_distribution<double>(0.0, window)(rng);
    const auto reached = std::chrono::steady_clock::now();
    while (!finished && std::chrono::duration<double>(std::chrono::steady_clock::now() - reached).count() < delay) poll();
    if (finished) {
      ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "run " << k << " failed; log " << log;
    } else {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      ++kills;
    }
    const std::string stage = finished ? "finished" : StageReached(log);
    ++stages[stage];
    std::printf("run %2zu: %s %.2f s after the %s banner (%s)\n", k, finished ? "finished" : "killed", delay,
                target.c_str(), stage.c_str());
    if (fs::exists(ws + "/database.db")) {
      EXPECT_EQ(IntegrityCheck(ws + "/database.db"), "ok") << "after run " << k;
    }
  }
  for (const auto& [stage, count] : stages) std::printf("%d runs ended in %s\n", count, stage.c_str());
  const auto last = testing::RunRgm(command_line(ws));
  ASSERT_EQ(last.exit_code, 0) << last.output;
  EXPECT_EQ(testing::DumpDatabase(ws + "/database.db"), testing::DumpDatabase(dir.File("straight/database.db")));
  EXPECT_EQ(ReadModel(ws + "/sparse/0").images.size(), straight_model.images.size());
  EXPECT_FALSE(fs::exists(ws + "/sparse.partial/0/cameras.bin") && !fs::exists(ws + "/sparse/0/cameras.bin"));
  EXPECT_GE(kills, 10);
  EXPECT_GE(stages.size() - stages.count("finished"), 2u) << "the kills all landed in one stage";
}

}  // namespace
}  // namespace rgm
