#include "util/threads.h"

#include <dlfcn.h>
#include <stdlib.h>
#include <torch/torch.h>

#include <opencv2/core.hpp>
#include <thread>

namespace rgm {

int SetThreads(int threads) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  torch::set_num_threads(threads);
  // OpenBLAS's own pthreads fight LibTorch's OpenMP threads for the cores
  // (measured here: 7x slower small GEMMs); LibTorch parallelises itself.
  using SetBlasThreads = void (*)(int);
  if (auto fn = reinterpret_cast<SetBlasThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) fn(1);
  cv::setNumThreads(threads);
  return threads;
}

std::string BlasLibrary() {
  void* symbol = dlsym(RTLD_DEFAULT, "sgemm_");
  Dl_info info;
  if (!symbol || !dladdr(symbol, &info) || !info.dli_fname) return "none";
  char resolved[4096];
  return realpath(info.dli_fname, resolved) ? std::string(resolved) : std::string(info.dli_fname);
}

}  // namespace rgm
