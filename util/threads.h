// Thread count of LibTorch (and OpenCV): LibTorch starts with one thread on
// some machines, so every command sets it explicitly.
#pragma once

namespace rgm {

// Sets intra-op threads to `threads`, or to the number of cores when <= 0.
// Returns the count set.
int SetThreads(int threads);

}  // namespace rgm
