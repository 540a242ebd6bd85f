#include "util/allocator.h"

#include <malloc.h>

#include <cstdlib>
#include <cstring>

#include "util/logging.h"

namespace rgm {

void KeepLargeFreedBlocks() {
  const char* setting = std::getenv("RGM_KEEP_FREED_BLOCKS");
  if (setting && !std::strcmp(setting, "0")) return;
  constexpr int kLimit = 1 << 30;
  if (mallopt(M_MMAP_THRESHOLD, kLimit) != 1 || mallopt(M_TRIM_THRESHOLD, kLimit) != 1) {
    LOG_WARN << "the allocator kept its thresholds: large blocks go back to the kernel after each use (slower)";
  }
}

}  // namespace rgm
