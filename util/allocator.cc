#include "util/allocator.h"

#include <malloc.h>
#include <sys/mman.h>
#include <unistd.h>

#include <climits>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

#include "util/logging.h"

namespace rgm {
namespace {

bool kept = false;
size_t advised = 0;

bool Off(const char* variable) {
  const char* setting = std::getenv(variable);
  return setting && !std::strcmp(setting, "0");
}

// Grows the main heap by kHugePageHeapBytes (two blocks under the mmap
// threshold, freed at once: the trim threshold keeps them), then advises the
// range from the first block to the program break for huge pages. Where the
// heap cannot grow in one piece (sbrk fails, another mapping in the way),
// nothing is advised and the heap works as before.
void ReserveHugePageHeap() {
  constexpr uintptr_t kHuge = uintptr_t{2} << 20;
  constexpr size_t kHalf = kHugePageHeapBytes / 2;
  char* first = static_cast<char*>(std::malloc(kHalf));
  char* second = first ? static_cast<char*>(std::malloc(kHalf)) : nullptr;
  const uintptr_t end = reinterpret_cast<uintptr_t>(sbrk(0));
  const uintptr_t a = reinterpret_cast<uintptr_t>(first), b = reinterpret_cast<uintptr_t>(second);
  std::free(second);
  std::free(first);
  // Both blocks from the heap's top, one after the other (mmap'd blocks lie
  // far above the program break).
  if (b == 0 || end == static_cast<uintptr_t>(-1) || b < a || b + kHalf > end) return;
  const uintptr_t from = (a + kHuge - 1) & ~(kHuge - 1), to = end & ~(kHuge - 1);
  if (to > from && madvise(reinterpret_cast<void*>(from), to - from, MADV_HUGEPAGE) == 0) advised = to - from;
}

}  // namespace

void KeepLargeFreedBlocks() {
  if (Off("RGM_KEEP_FREED_BLOCKS")) return;
  constexpr int kLimit = 1 << 30;
  static_assert(kHugePageHeapBytes / 2 < static_cast<size_t>(kLimit) && kHugePageHeapBytes < INT_MAX,
                "the reservation's blocks must stay under the mmap threshold and the heap under the trim threshold");
  if (mallopt(M_MMAP_THRESHOLD, kLimit) != 1 || mallopt(M_TRIM_THRESHOLD, INT_MAX) != 1) {
    LOG_WARN << "the allocator kept its thresholds: large blocks go back to the kernel after each use (slower)";
    return;
  }
  kept = true;
  if (Off("RGM_HUGE_PAGES")) return;
  // One arena: the worker threads' blocks (OpenCV's loops, LibTorch's) come
  // from the reserved range too, not from heaps of their own.
  mallopt(M_ARENA_MAX, 1);
  ReserveHugePageHeap();
}

std::string HeapSetup() {
  if (!kept) return "glibc's defaults (large blocks go back to the kernel)";
  std::string s = "large freed blocks kept";
  if (advised == 0) return s + "; no range advised for huge pages";
  s += "; " + std::to_string(advised >> 20) + " MiB of heap advised for huge pages";
  const std::string mode = TransparentHugePagesMode();
  if (!mode.empty()) s += " (transparent_hugepage: " + mode + ")";
  return s;
}

std::string TransparentHugePagesMode() {
  std::ifstream setting("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string modes;
  if (!std::getline(setting, modes)) return "";
  const size_t open = modes.find('['), close = modes.find(']');
  return open != std::string::npos && close != std::string::npos && close > open ? modes.substr(open + 1, close - open - 1)
                                                                                   : "";
}

long long HugePageHeapBytes() {
  std::ifstream smaps("/proc/self/smaps");
  if (!smaps) return -1;
  std::string line;
  bool heap = false;
  long long total = 0;
  while (std::getline(smaps, line)) {
    // A mapping's first line starts with its address range; its fields are "Name: value".
    const size_t space = line.find(' ');
    if (space == std::string::npos || space == 0) continue;
    if (line[space - 1] != ':') {
      heap = line.find("[heap]") != std::string::npos;
    } else if (heap && line.rfind("AnonHugePages:", 0) == 0) {
      total += std::atoll(line.c_str() + 14) * 1024;
    }
  }
  return total;
}

}  // namespace rgm
