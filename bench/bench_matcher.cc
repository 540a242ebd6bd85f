// Matcher speed: milliseconds per pair (both directions, through the
// dense-match API), peak memory, GFLOPs per pair and the achieved GFLOP/s
// beside the machine's measured matrix-product GFLOP/s. A benchmark, not a
// test: it prints figures. One configuration per process (peak memory).
#include <torch/torch.h>
#include <torch/csrc/autograd/profiler_legacy.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>

#include "matcher/dense_matcher.h"
#include "network/flops.h"
#include "network/weights.h"
#include "util/allocator.h"
#include "util/profile.h"
#include "util/threads.h"
#include "util/timer.h"

using namespace rgm;

namespace {
double PeakMemoryMiB() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  }
  return -1;
}

double MatmulGflops() {
  torch::NoGradGuard g;
  auto a = torch::rand({2048, 2048}), b = torch::rand({2048, 2048});
  torch::mm(a, b);
  Timer t;
  const int reps = 5;
  for (int i = 0; i < reps; ++i) torch::mm(a, b);
  return reps * 2.0 * 2048.0 * 2048.0 * 2048.0 / t.ElapsedSeconds() / 1e9;
}
}  // namespace

int main(int argc, char** argv) {
  rgm::KeepLargeFreedBlocks();
  const int threads = SetThreads(getenv("RGM_BENCH_THREADS") ? std::atoi(getenv("RGM_BENCH_THREADS")) : 0);
  if (argc == 2 && !std::strcmp(argv[1], "--matmul")) {
    std::printf("matmul %.1f GFLOP/s (2048^3 sgemm, %d threads)\n", MatmulGflops(), threads);
    return 0;
  }
  if (argc < 4) {
    std::fprintf(stderr, "usage: rgm_bench_matcher PRESET WIDTH HEIGHT [REPEATS [ITERATIONS [CERTAINTY head|fb [PRECISION float32|bfloat16|mixed|auto]]]] | --matmul\n"
                         "  RGM_BENCH_THREADS=N: N threads (default: all cores)\n");
    return 1;
  }
  const std::string preset = argv[1];
  const int width = std::atoi(argv[2]), height = std::atoi(argv[3]);
  const int repeats = argc > 4 ? std::atoi(argv[4]) : 3;
  const std::string weights = "/tmp/rgm_bench_" + preset + ".rgmw";
  {
    torch::manual_seed(0);
    MatcherNet net(PresetOptions(preset));
    SaveMatcherNet(net, weights);
  }
  DenseMatcherOptions o;
  o.weights_path = weights;
  o.max_image_size = std::max(width, height);
  o.certainty = ParseChoice(CertaintySourceChoices(), argc > 6 ? argv[6] : "head", "certainty");
  if (argc > 7) o.precision = ParseChoice(PrecisionChoices(), argv[7], "precision");
  if (argc > 5) o.iterations = argv[5];
  // Random images under a random network rarely pass the forward-backward
  // check at 1/8, so the overlap check would stop every pair there and this
  // would time a third of the network. A benchmark of the whole network
  // (a pair that overlaps) turns it off.
  o.min_overlap = 0;
  o.threads = threads;
  RGMDenseMatcher matcher(o);
  cv::Mat a(height, width, CV_8UC3), b(height, width, CV_8UC3);
  cv::randu(a, 0, 255);
  cv::randu(b, 0, 255);
  matcher.SetFullResolution(false);  // as rgm reconstruct (anchored keypoints) runs it
  matcher.Match(a, b);  // warm-up
  if (getenv("RGM_PROFILE")) {
    torch::autograd::profiler::RecordProfile guard(getenv("RGM_PROFILE"));
    matcher.Match(a, b);
  }
  Profile::Global().Reset();
  Timer t;
  for (int i = 0; i < repeats; ++i) matcher.Match(a, b);
  if (getenv("RGM_SECTIONS")) std::printf("%s", Profile::Global().Table(t.ElapsedSeconds()).c_str());
  const double ms = 1000.0 * t.ElapsedSeconds() / repeats;
  const RGMOptions& opt = matcher.net()->options();
  const int m = opt.SizeMultiple();
  const int ph = (height + m - 1) / m * m, pw = (width + m - 1) / m * m;
  const std::array<int, 3> iters = matcher.iterations();
  FlopCount count = CountMacs(opt, ph, pw, iters, true);
  if (o.certainty != CertaintySource::kHead) count.uncertainty = 0;  // the forward-backward check instead
  const double gflops = 2.0 * count.Total() / 1e9;
  std::printf("%-6s %4dx%-4d  %8.0f ms/pair  peak %6.0f MiB  %7.1f GFLOP/pair  %6.1f GFLOP/s  (%d threads, iters %d,%d,%d, certainty %s, %s)\n",
              preset.c_str(), width, height, ms, PeakMemoryMiB(), gflops, gflops / (ms / 1000.0), threads,
              iters[0], iters[1], iters[2], ChoiceName(CertaintySourceChoices(), o.certainty).c_str(),
              matcher.PrecisionName().c_str());
  std::printf("       GFLOP: pyramid %.1f, transformers %.1f, correlation %.1f, refinement %.1f, uncertainty %.1f; "
              "%.2fM matcher parameters\n",
              2e-9 * count.pyramid, 2e-9 * count.transformers, 2e-9 * count.correlation, 2e-9 * count.refinement,
              2e-9 * count.uncertainty, CountParameters(opt) / 1e6);
  return 0;
}
