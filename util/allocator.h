// How the process's heap treats large blocks. glibc returns every block over
// 32 MB to the kernel when it is freed (mmap), so the next one of the same
// size is faulted in again page by page and zeroed: the 1/8 correlation
// volume of a 512x384 pair (2 x 3072 x 3072 floats, 75 MB) cost 231 ms to
// build that way against 43 ms with the blocks kept (the matrix product
// itself 32 ms). Kept blocks are reused by the next pair; the peak is the
// same, but the memory is not handed back until the process ends.
#pragma once

namespace rgm {

// Keeps freed blocks up to 1 GiB in the heap (mmap and trim thresholds);
// called once at start-up by the programs that run the network.
// RGM_KEEP_FREED_BLOCKS=0 leaves glibc's defaults (for comparisons).
void KeepLargeFreedBlocks();

}  // namespace rgm
