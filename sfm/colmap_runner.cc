#include "sfm/colmap_runner.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include "util/logging.h"

extern char** environ;

namespace rgm {
namespace {

// Kills and reaps a child that an exception leaves behind (rgm's own error
// while waiting); released once the child has been waited for.
class ChildGuard {
 public:
  explicit ChildGuard(pid_t pid) : pid_(pid) {}
  ~ChildGuard() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    int status;
    waitpid(pid_, &status, 0);
  }
  void Release() { pid_ = -1; }

 private:
  pid_t pid_;
};

// Starts `argv` with stdout and stderr on `out_fd`, stdin on /dev/null, Qt
// headless. fork + exec rather than posix_spawn: the child asks the kernel
// for SIGKILL when rgm dies (PR_SET_PDEATHSIG), so no colmap outlives a
// killed or interrupted rgm and goes on writing the workspace (the signal
// follows the forking thread: stages call this from the main thread).
// Between fork and exec only async-signal-safe calls.
pid_t SpawnColmap(const std::string& binary, std::vector<std::string> argv_s, int out_fd) {
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::vector<std::string> env_s;
  for (char** e = environ; *e; ++e) {
    if (std::strncmp(*e, "QT_QPA_PLATFORM=", 16) != 0) env_s.emplace_back(*e);
  }
  env_s.emplace_back("QT_QPA_PLATFORM=offscreen");
  std::vector<char*> envp;
  for (auto& e : env_s) envp.push_back(e.data());
  envp.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) {
    close(out_fd);
    RGM_USER_ERROR << "cannot start " << binary << ": " << std::strerror(errno);
  }
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (getppid() != parent) _exit(127);  // rgm died before the request took
    const int null = open("/dev/null", O_RDONLY);
    if (null < 0 || dup2(null, STDIN_FILENO) < 0 || dup2(out_fd, STDOUT_FILENO) < 0 || dup2(out_fd, STDERR_FILENO) < 0) {
      _exit(127);
    }
    execve(binary.c_str(), argv.data(), envp.data());
    _exit(127);
  }
  return pid;
}

// A command's output (stdout and stderr), whatever its exit status.
std::string ColmapOutput(const std::string& binary, const std::vector<std::string>& argv) {
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) RGM_USER_ERROR << "cannot run " << binary << ": " << std::strerror(errno);
  const pid_t pid = SpawnColmap(binary, argv, fds[1]);
  close(fds[1]);
  ChildGuard guard(pid);
  std::string text;
  char buf[4096];
  ssize_t n;
  while ((n = read(fds[0], buf, sizeof(buf))) != 0) {
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    text.append(buf, static_cast<size_t>(n));
  }
  close(fds[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  guard.Release();
  return text;
}

}  // namespace

std::string FindColmapBinary(const std::string& binary) {
  auto executable = [](const std::string& p) {
    struct stat st;
    return stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && access(p.c_str(), X_OK) == 0;
  };
  if (binary.find('/') != std::string::npos) {
    if (!executable(binary)) RGM_USER_ERROR << "colmap binary '" << binary << "' does not exist or is not executable";
    return binary;
  }
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    const std::string candidate = (dir.empty() ? "." : dir) + "/" + binary;
    if (executable(candidate)) return candidate;
  }
  RGM_USER_ERROR << "colmap binary '" << binary
                 << "' not found on PATH (install COLMAP 3.8: scripts/install_deps.sh, or pass --colmap_path)";
}

void RunColmap(const ColmapOptions& o, const std::string& command, const std::vector<std::string>& args) {
  RGM_CHECK(!o.log_path.empty()) << "colmap log path not set";
  const std::string binary = FindColmapBinary(o.binary);
  std::vector<std::string> argv_s = {binary, command};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  {
    std::ofstream log(o.log_path, std::ios::app);
    if (!log) RGM_USER_ERROR << o.log_path << ": cannot write the colmap log";
    log << "\n$";
    for (const auto& a : argv_s) log << " " << a;
    log << "\n";
  }
  const int fd = open(o.log_path.c_str(), O_WRONLY | O_APPEND | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) RGM_USER_ERROR << o.log_path << ": cannot write the colmap log";
  const pid_t pid = SpawnColmap(binary, argv_s, fd);
  close(fd);
  ChildGuard guard(pid);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) RGM_USER_ERROR << "waiting for colmap " << command << " failed";
  }
  guard.Release();
  if (WIFEXITED(status) && WEXITSTATUS(status) == 127) {
    RGM_USER_ERROR << "cannot start " << binary << " (exit status 127; log: " << o.log_path << ")";
  }
  if (WIFSIGNALED(status)) {
    RGM_USER_ERROR << "colmap " << command << " was killed by signal " << WTERMSIG(status) << " (log: " << o.log_path
                   << ")";
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    // The last error line colmap wrote says why.
    std::ifstream log(o.log_path);
    std::string line, reason;
    while (std::getline(log, line)) {
      if (line.find("ERROR") != std::string::npos || line.rfind("F1", 0) == 0 || line.rfind("E1", 0) == 0) reason = line;
    }
    RGM_USER_ERROR << "colmap " << command << " failed with exit status " << WEXITSTATUS(status)
                   << (reason.empty() ? "" : ": " + reason) << " (log: " << o.log_path << ")";
  }
}

std::set<std::string> ColmapOptionNames(const ColmapOptions& o, const std::string& command) {
  const std::string binary = FindColmapBinary(o.binary);
  const std::string text = ColmapOutput(binary, {binary, command, "-h"});
  std::set<std::string> names;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    const auto start = line.find("--");
    if (start == std::string::npos || line.find_first_not_of(' ') != start) continue;
    const auto end = line.find_first_of(" \t", start);
    names.insert(line.substr(start + 2, end == std::string::npos ? std::string::npos : end - start - 2));
  }
  if (names.size() < 3) {
    RGM_USER_ERROR << binary << " " << command << " -h listed no options (not a COLMAP binary?): " << text.substr(0, 200);
  }
  return names;
}

namespace {

// Option names colmap renamed, old -> new (COLMAP 4.0: images became frames
// of rigs, and the multi-threading threshold names its CPU).
const std::map<std::string, std::string>& RenamedOptions() {
  static const std::map<std::string, std::string> renamed = {
      {"Mapper.ba_global_images_ratio", "Mapper.ba_global_frames_ratio"},
      {"Mapper.ba_global_images_freq", "Mapper.ba_global_frames_freq"},
      {"Mapper.ba_min_num_residuals_for_multi_threading", "Mapper.ba_min_num_residuals_for_cpu_multi_threading"},
      {"SiftExtraction.use_gpu", "FeatureExtraction.use_gpu"},
      {"SiftExtraction.num_threads", "FeatureExtraction.num_threads"},
      {"SiftMatching.use_gpu", "FeatureMatching.use_gpu"},
      {"SiftMatching.num_threads", "FeatureMatching.num_threads"},
  };
  return renamed;
}

}  // namespace

std::string ColmapVersion(const ColmapOptions& o) {
  static std::map<std::string, std::string> cache;
  const std::string binary = FindColmapBinary(o.binary);
  const auto it = cache.find(binary);
  if (it != cache.end()) return it->second;
  const std::string text = ColmapOutput(binary, {binary, "help"});
  std::string version;
  const auto at = text.find("COLMAP ");
  if (at != std::string::npos) {
    std::istringstream words(text.substr(at + 7));
    words >> version;
  }
  return cache[binary] = version;
}

std::map<std::string, std::string> DefaultsForBinary(const ColmapOptions& o, const std::string& command,
                                                     const std::map<std::string, std::string>& defaults,
                                                     const std::map<std::string, std::string>& given) {
  std::map<std::string, std::string> out;
  bool any = false;
  for (const auto& [name, value] : defaults) any |= !given.count(name);
  if (!any) return out;
  static std::set<std::string> logged;  // one line per binary, command and option
  const std::set<std::string> known = ColmapOptionNames(o, command);
  const std::string tag = FindColmapBinary(o.binary) + " " + command + " ";
  for (const auto& [name, value] : defaults) {
    if (given.count(name)) continue;
    if (known.count(name)) {
      out[name] = value;
      continue;
    }
    const auto renamed = RenamedOptions().find(name);
    const bool has_new = renamed != RenamedOptions().end() && known.count(renamed->second);
    if (has_new && !given.count(renamed->second)) out[renamed->second] = value;
    if (logged.insert(tag + name).second) {
      LOG_INFO << "colmap " << ColmapVersion(o) << " " << command << ": rgm's default --" << name << " " << value
               << (has_new ? " passed as --" + renamed->second : std::string(" left out (this colmap has no such option)"));
    }
  }
  return out;
}

std::vector<std::string> OptionArgs(const std::map<std::string, std::string>& options) {
  std::vector<std::string> args;
  for (const auto& [k, v] : options) {
    args.push_back("--" + k);
    args.push_back(v);
  }
  return args;
}

void ColmapOptions::Check(const std::string& mapper_command) const {
  FindColmapBinary(binary);
  const auto check_names = [&](const std::map<std::string, std::string>& given, const std::string& command) {
    if (given.empty()) return;
    const std::set<std::string> known = ColmapOptionNames(*this, command);
    for (const auto& entry : given) {
      if (!known.count(entry.first)) {
        RGM_USER_ERROR << "--" << entry.first << ": colmap " << command << " has no such option (colmap " << command
                       << " -h lists them)";
      }
    }
  };
  check_names(mapper_options, mapper_command);
  check_names(ba_options, "bundle_adjuster");
}

void RunBundleAdjuster(const ColmapOptions& options, const std::string& model_path) {
  std::vector<std::string> args = {"--input_path", model_path, "--output_path", model_path};
  const auto extra = OptionArgs(options.ba_options);
  args.insert(args.end(), extra.begin(), extra.end());
  RunColmap(options, "bundle_adjuster", args);
}

}  // namespace rgm
