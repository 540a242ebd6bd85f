// kill -9 at random moments of `rgm reconstruct` (matching, verification,
// mapping), each followed by a rerun: the workspace stays consistent and the
// final database is the one an uninterrupted run writes, byte for byte.
#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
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

// Runs `args` to the end, polling its log: the seconds from each stage's
// banner to the next banner seen (the last stage's, to the exit). A stage
// shorter than the poll may be missed; its time goes to the stage before.
std::map<std::string, double> StageSeconds(const std::vector<std::string>& args, const std::string& log,
                                           int* exit_code) {
  const pid_t pid = testing::SpawnRgm(args, log);
  std::map<std::string, double> seconds;
  if (pid < 0) return seconds;
  std::string stage = "start-up";
  auto since = std::chrono::steady_clock::now();
  int status = 0;
  for (bool finished = false; !finished;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    finished = waitpid(pid, &status, WNOHANG) == pid;
    const std::string now_in = finished ? "exit" : StageReached(log);
    if (now_in == stage) continue;
    const auto now = std::chrono::steady_clock::now();
    seconds[stage] = std::chrono::duration<double>(now - since).count();
    stage = now_in;
    since = now;
  }
  *exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return seconds;
}

TEST(Reliability, KilledAtRandomMomentsTheRerunsEndWithTheUninterruptedDatabase) {
  testing::TempDir dir;
  const std::string images = dir.File("images");
  testing::RenderDataset(TestScene(11), ArcCameras(7, 320, 240, 5.0, 60.0, 1.0), images);
  const std::vector<std::string> args = {"reconstruct",         "--image_path", images,
                                         "--Matcher.max_image_size", "192", "--Mapper.min_model_size", "3",
                                         "--Matcher.threads",   "1"};
  const auto with_workspace = [&](const std::string& ws) {
    std::vector<std::string> run_args = args;
    run_args.push_back("--workspace_path");
    run_args.push_back(ws);
    return run_args;
  };
  // The uninterrupted run, timed stage by stage on this machine: the kill
  // windows below are fractions of these times, so that a faster matcher or
  // a slower machine still has its kills land inside the stages.
  int ref_exit = -1;
  const auto took = StageSeconds(with_workspace(dir.File("straight")), dir.File("straight.log"), &ref_exit);
  ASSERT_EQ(ref_exit, 0) << "log " << dir.File("straight.log");
  ASSERT_TRUE(took.count("match") && took.count("map")) << "log " << dir.File("straight.log");
  const Model straight_model = ReadModel(dir.File("straight/sparse/0"));
  ASSERT_GE(straight_model.images.size(), 3u);
  std::printf("uninterrupted: match %.2f s, map %.2f s (to the exit)\n", took.at("match"), took.at("map"));

  // Killed again and again in one workspace, each run resuming the last.
  // Each run is killed at a random moment after the banner of a chosen
  // stage: 5 in matching, 2 in verification, 5 in mapping. The 5 matching
  // windows together span 80 % of the matching's time, so matching (which
  // keeps what each killed run finished) is still under way at the fifth
  // kill; mapping starts over in each run, so each of its windows is 80 % of
  // it. A run that finishes first is not killed; the next one resumes it.
  std::mt19937 rng(20261216);
  const double match_window = 0.8 * took.at("match") / 5, map_window = 0.8 * took.at("map");
  const std::vector<std::pair<std::string, double>> targets = {
      {"match", match_window}, {"match", match_window}, {"match", match_window}, {"match", match_window},
      {"match", match_window}, {"verify", 0.05},        {"verify", 0.05},        {"map", map_window},
      {"map", map_window},     {"map", map_window},     {"map", map_window},     {"map", map_window}};
  const std::string ws = dir.File("killed");
  std::map<std::string, int> stages;
  int kills = 0;
  for (size_t k = 0; k < targets.size(); ++k) {
    const auto& [target, window] = targets[k];
    const std::string log = dir.File("run" + std::to_string(k) + ".log");
    const pid_t pid = testing::SpawnRgm(with_workspace(ws), log);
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
  std::string line;
  for (const auto& a : with_workspace(ws)) line += a + " ";
  const auto last = testing::RunRgm(line);
  ASSERT_EQ(last.exit_code, 0) << last.output;
  EXPECT_EQ(testing::DumpDatabase(ws + "/database.db"), testing::DumpDatabase(dir.File("straight/database.db")));
  EXPECT_EQ(ReadModel(ws + "/sparse/0").images.size(), straight_model.images.size());
  EXPECT_FALSE(fs::exists(ws + "/sparse.partial/0/cameras.bin") && !fs::exists(ws + "/sparse/0/cameras.bin"));
  EXPECT_GE(kills, 10);
  EXPECT_GE(stages["match"], 4) << "matching finished before its kills";
  // And some of them cut the pair loop itself: a later run resumed from a
  // part of the pairs, not from none or all.
  int partial_resumes = 0;
  for (size_t k = 1; k < targets.size(); ++k) {
    std::ifstream in(dir.File("run" + std::to_string(k) + ".log"));
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    int done = 0, all = 0;
    const auto at = text.find("resuming: ");
    if (at != std::string::npos && std::sscanf(text.c_str() + at, "resuming: %d of %d pairs", &done, &all) == 2 &&
        done > 0 && done < all) {
      ++partial_resumes;
    }
  }
  EXPECT_GE(partial_resumes, 1) << "no kill landed between two matched pairs";
  EXPECT_GE(stages.size() - stages.count("finished"), 2u) << "the kills all landed in one stage";
}

}  // namespace
}  // namespace rgm
