// How the process's heap treats large blocks.
//
// glibc returns every block over 32 MB to the kernel when it is freed (mmap),
// so the next one of the same size is faulted in again page by page and
// zeroed: the 1/8 correlation volume of a 512x384 pair (2 x 3072 x 3072
// floats, 75 MB) cost 231 ms to build that way against 43 ms with the blocks
// kept (the matrix product itself 32 ms). Kept blocks are reused by the next
// pair; the peak is the same, but the memory is not handed back until the
// process ends.
//
// The first pages a run touches are faulted in 4 KiB at a time all the same
// (about 260000 faults on a 9-image scene of 6-megapixel photographs, 1.7 s
// of system time on two cores). So the heap is reserved once, up front, as one
// range advised for transparent huge pages (2 MiB), and every thread
// allocates from it (one arena): the faults drop to about 30000 and the
// network, the anchors' corner measure and the alignment's SIFT pyramids
// run 5-55 % faster. The reservation is address space only; a page counts
// towards the resident size once it is touched, as before.
#pragma once

#include <cstddef>
#include <string>

namespace rgm {

// Keeps freed blocks up to 1 GiB in the heap (mmap and trim thresholds), one
// arena for all threads, and grows the heap by kHugePageHeapBytes, that range
// advised for huge pages; called once at start-up by the programs
// that run the network. RGM_KEEP_FREED_BLOCKS=0 leaves glibc's defaults,
// RGM_HUGE_PAGES=0 keeps the blocks but reserves nothing (for comparisons).
void KeepLargeFreedBlocks();

constexpr size_t kHugePageHeapBytes = size_t{3} << 29;  // 1.5 GiB

// What KeepLargeFreedBlocks set up, in words (for `rgm --version`): whether
// blocks are kept, the range advised for huge pages, and the kernel's
// transparent_hugepage setting.
std::string HeapSetup();

// The kernel's transparent huge page mode (the bracketed choice of
// /sys/kernel/mm/transparent_hugepage/enabled: "always", "madvise" or
// "never"); "" where it cannot tell.
std::string TransparentHugePagesMode();

// The bytes of the process's heap that the kernel backs with huge pages now
// (AnonHugePages of [heap] in /proc/self/smaps); -1 where it cannot tell.
long long HugePageHeapBytes();

}  // namespace rgm
