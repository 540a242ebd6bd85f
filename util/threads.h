// Thread count of LibTorch (and OpenCV): LibTorch starts with one thread on
// some machines, so every command sets it explicitly.
#pragma once

#include <string>

namespace rgm {

// Sets intra-op threads to `threads`, or to the number of cores when <= 0.
// Returns the count set.
int SetThreads(int threads);

// The file of the library whose sgemm_ this process calls (LibTorch's float32
// matrix products go through it), or "none" where no library exports one.
// Several can export it (OpenBLAS, ATLAS, the reference BLAS); the dynamic
// linker takes the first loaded, and ATLAS's is several times slower here.
std::string BlasLibrary();

}  // namespace rgm
