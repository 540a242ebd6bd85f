#include "sfm/colmap_runner.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <sstream>

#include "util/files.h"
#include "util/hash.h"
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

// A command's output (stdout and stderr), whatever its exit status (in
// `status`, when given: waitpid's).
std::string ColmapOutput(const std::string& binary, const std::vector<std::string>& argv, int* exit_status = nullptr) {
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
  if (exit_status) *exit_status = status;
  return text;
}

// The folder of the help texts kept between runs: $RGM_CACHE_DIR (set and
// empty: none kept), else $XDG_CACHE_HOME/rgm, else $HOME/.cache/rgm; "" when
// there is none.
std::string HelpCacheFolder() {
  if (const char* dir = std::getenv("RGM_CACHE_DIR")) return *dir ? std::string(dir) + "/colmap-help" : "";
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg) return std::string(xdg) + "/rgm/colmap-help";
  if (const char* home = std::getenv("HOME"); home && *home) return std::string(home) + "/.cache/rgm/colmap-help";
  return "";
}

// What identifies the program a binary path runs: its size, change time and
// inode, and for a script (a wrapper such as scripts/install_colmap.sh
// writes) its text and the same of each executable file it names by
// absolute path (the loader and the colmap it runs; not a log it appends
// to). "" when the path is no executable file.
std::string BinaryIdentity(const std::string& path) {
  const auto stamp = [](const std::string& p, std::string* out) {
    struct stat st;
    if (stat(p.c_str(), &st) != 0 || !S_ISREG(st.st_mode) || access(p.c_str(), X_OK) != 0) return false;
    std::ostringstream s;
    s << p << ' ' << st.st_size << ' ' << st.st_mtim.tv_sec << '.' << st.st_mtim.tv_nsec << ' ' << st.st_ctim.tv_sec
      << '.' << st.st_ctim.tv_nsec << ' ' << st.st_ino << '\n';
    *out += s.str();
    return true;
  };
  std::string id;
  if (!stamp(path, &id)) return "";
  std::ifstream in(path, std::ios::binary);
  char head[2] = {0, 0};
  in.read(head, 2);
  if (head[0] == '#' && head[1] == '!') {
    std::string text = "#!";
    text.resize(1 << 16);
    in.read(&text[2], static_cast<std::streamsize>(text.size() - 2));
    text.resize(2 + static_cast<size_t>(in.gcount()));
    id += text;
    std::istringstream words(text);
    std::string word;
    while (words >> word) {
      for (size_t at = word.find('/'); at != std::string::npos; at = word.find('/', at + 1)) {
        if (at > 0 && word[at - 1] != '=' && word[at - 1] != ':' && word[at - 1] != '"' && word[at - 1] != '\'') continue;
        const size_t end = word.find_first_of(":\"';", at);
        stamp(word.substr(at, end == std::string::npos ? std::string::npos : end - at), &id);
      }
    }
  }
  return id;
}

// `argv`'s output as ColmapOutput gives it, kept on disk between runs (in
// HelpCacheFolder) under the binary's identity and the arguments: COLMAP 4.2
// takes 0.25-0.3 s of two cores to print its help here (3.8: 0.02 s), which
// every run otherwise paid once for its version and once per command it asks
// the options of. Only outputs of a run that exited 0 are kept.
std::string KeptColmapOutput(const std::string& binary, const std::vector<std::string>& argv) {
  const std::string folder = HelpCacheFolder();
  const std::string identity = folder.empty() ? "" : BinaryIdentity(binary);
  if (identity.empty()) return ColmapOutput(binary, argv);
  uint64_t h = Fnv1aField(kFnvOffset, "colmap-help-1");
  h = Fnv1aField(h, identity);
  for (const std::string& a : std::vector<std::string>(argv.begin() + 1, argv.end())) h = Fnv1aField(h, a);
  const std::string file = folder + "/" + Hex16(h) + ".txt";
  {
    std::ifstream in(file, std::ios::binary);
    if (in) {
      std::ostringstream text;
      text << in.rdbuf();
      if (in.good() || in.eof()) return text.str();
    }
  }
  int status = -1;
  std::string text = ColmapOutput(binary, argv, &status);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0 && !text.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(folder, ec);
    try {
      WriteFileAtomically(file, text);
    } catch (const UserError&) {
      // An unwritable cache only costs the next run the same wait.
    }
  }
  return text;
}

// The output of `argv` (argv[0] the binary), run once per process: later
// and concurrent callers get the first run's. `policy`: std::launch::async
// starts it now on its own thread, deferred on the first get().
std::shared_future<std::string> ColmapOutputRun(const std::string& binary, const std::vector<std::string>& argv,
                                                std::launch policy) {
  static std::mutex mutex;
  static std::map<std::vector<std::string>, std::shared_future<std::string>> runs;
  std::lock_guard<std::mutex> lock(mutex);
  const auto it = runs.find(argv);
  if (it != runs.end()) return it->second;
  return runs[argv] = std::async(policy, [binary, argv] { return KeptColmapOutput(binary, argv); }).share();
}

std::string ColmapOutputOnce(const std::string& binary, const std::vector<std::string>& argv) {
  return ColmapOutputRun(binary, argv, std::launch::deferred).get();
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
  const std::vector<std::string> translated = ArgsForBinary(o, command, args);
  argv_s.insert(argv_s.end(), translated.begin(), translated.end());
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
  static std::map<std::string, std::set<std::string>> cache;  // binary + command -> names
  const std::string key = binary + "\n" + command;
  const auto cached = cache.find(key);
  if (cached != cache.end()) return cached->second;
  const std::string text = ColmapOutputOnce(binary, {binary, command, "-h"});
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
  return cache[key] = names;
}

namespace {

// Option names colmap renamed, 3.x -> 4.x (COLMAP 4.0: images became
// frames of rigs, the multi-threading threshold names its CPU, the solver's
// settings moved to BundleAdjustmentCeres.*); taken from each binary's -h.
const std::vector<std::pair<std::string, std::string>>& RenamedOptions() {
  static const std::vector<std::pair<std::string, std::string>> renamed = {
      {"Mapper.ba_global_images_ratio", "Mapper.ba_global_frames_ratio"},
      {"Mapper.ba_global_images_freq", "Mapper.ba_global_frames_freq"},
      {"Mapper.snapshot_images_freq", "Mapper.snapshot_frames_freq"},
      {"Mapper.fix_existing_images", "Mapper.fix_existing_frames"},
      {"Mapper.local_ba_min_tri_angle", "Mapper.ba_local_min_tri_angle"},
      {"Mapper.ba_min_num_residuals_for_multi_threading", "Mapper.ba_min_num_residuals_for_cpu_multi_threading"},
      {"BundleAdjustment.max_num_iterations", "BundleAdjustmentCeres.max_num_iterations"},
      {"BundleAdjustment.max_linear_solver_iterations", "BundleAdjustmentCeres.max_linear_solver_iterations"},
      {"BundleAdjustment.function_tolerance", "BundleAdjustmentCeres.function_tolerance"},
      {"BundleAdjustment.gradient_tolerance", "BundleAdjustmentCeres.gradient_tolerance"},
      {"BundleAdjustment.parameter_tolerance", "BundleAdjustmentCeres.parameter_tolerance"},
      {"BundleAdjustment.refine_extrinsics", "BundleAdjustment.refine_rig_from_world"},
      {"SiftExtraction.use_gpu", "FeatureExtraction.use_gpu"},
      {"SiftExtraction.num_threads", "FeatureExtraction.num_threads"},
      {"SiftMatching.use_gpu", "FeatureMatching.use_gpu"},
      {"SiftMatching.num_threads", "FeatureMatching.num_threads"},
  };
  return renamed;
}

}  // namespace

std::string OtherVersionName(const std::string& name) {
  for (const auto& [old_name, new_name] : RenamedOptions()) {
    if (name == old_name) return new_name;
    if (name == new_name) return old_name;
  }
  return "";
}

namespace {

// The name `name` has in a binary that lists `known`: itself, its other
// version's name (either way), or "" when the binary has neither.
std::string NameInBinary(const std::string& name, const std::set<std::string>& known) {
  if (known.count(name)) return name;
  const std::string other = OtherVersionName(name);
  return !other.empty() && known.count(other) ? other : "";
}

}  // namespace

bool ColmapHasCommand(const ColmapOptions& o, const std::string& command) {
  FindColmapBinary(o.binary);  // a missing binary stays its own error
  try {
    return !ColmapOptionNames(o, command).empty();  // its -h, asked once per binary and command
  } catch (const UserError&) {
    return false;  // "Command not recognized": no options listed
  }
}

std::string ColmapVersion(const ColmapOptions& o) {
  static std::map<std::string, std::string> cache;
  const std::string binary = FindColmapBinary(o.binary);
  const auto it = cache.find(binary);
  if (it != cache.end()) return it->second;
  const std::string text = ColmapOutputOnce(binary, {binary, "help"});
  std::string version;
  const auto at = text.find("COLMAP ");
  if (at != std::string::npos) {
    std::istringstream words(text.substr(at + 7));
    words >> version;
  }
  return cache[binary] = version;
}

void PrefetchColmapHelp(const ColmapOptions& o, const std::vector<std::string>& commands) {
  std::string binary;
  try {
    binary = FindColmapBinary(o.binary);
  } catch (const UserError&) {
    return;
  }
  ColmapOutputRun(binary, {binary, "help"}, std::launch::async);
  for (const std::string& command : commands) ColmapOutputRun(binary, {binary, command, "-h"}, std::launch::async);
}

std::vector<std::string> ArgsForBinary(const ColmapOptions& o, const std::string& command,
                                       const std::vector<std::string>& args) {
  std::vector<std::string> out;
  std::set<std::string> known;
  static std::set<std::string> logged;  // one line per binary, command and option
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    const bool option = arg.rfind("--", 0) == 0 && arg.find('.') != std::string::npos && i + 1 < args.size();
    if (!option) {
      out.push_back(arg);
      continue;
    }
    if (known.empty()) known = ColmapOptionNames(o, command);
    const std::string name = arg.substr(2), there = NameInBinary(name, known);
    if (there != name && logged.insert(FindColmapBinary(o.binary) + " " + command + " " + name).second) {
      LOG_INFO << "colmap " << ColmapVersion(o) << " " << command << ": --" << name << " "
               << (there.empty() ? std::string("left out (this colmap has no such option)") : "passed as --" + there);
    }
    if (!there.empty()) {
      out.push_back("--" + there);
      out.push_back(args[i + 1]);
    }
    ++i;
  }
  return out;
}

SchemaVersion SchemaForNewDatabase(const ColmapOptions& o, const std::string& name) {
  if (!name.empty()) return ParseSchemaName(name, "database_schema");
  std::string version;
  try {
    version = ColmapVersion(o);
  } catch (const UserError&) {
    LOG_INFO << "no colmap binary '" << o.binary << "' found: a new database gets COLMAP 3.8's schema";
    return SchemaVersion::k38;
  }
  if (version.empty()) {
    LOG_INFO << o.binary << " reports no version: a new database gets COLMAP 3.8's schema";
    return SchemaVersion::k38;
  }
  return SchemaForColmapVersion(version);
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
      if (NameInBinary(entry.first, known).empty()) {
        const std::string version = ColmapVersion(*this);
        RGM_USER_ERROR << "--" << entry.first << ": colmap " << command
                       << " has no such option, under this name or its other version's ("
                       << (version.empty() ? "" : "COLMAP " + version + "; ") << "colmap " << command
                       << " -h lists them)";
      }
    }
  };
  check_names(mapper_options, mapper_command);
  check_names(ba_options, "bundle_adjuster");
  check_names(global_mapper_options, "global_mapper");
}

void RunBundleAdjuster(const ColmapOptions& options, const std::string& model_path) {
  std::vector<std::string> args = {"--input_path", model_path, "--output_path", model_path};
  const auto extra = OptionArgs(options.ba_options);
  args.insert(args.end(), extra.begin(), extra.end());
  RunColmap(options, "bundle_adjuster", args);
}

}  // namespace rgm
