// The Ceres solve shared by rotation and position averaging, and the
// thread count of every Ceres solve of the global path.
#pragma once

#include <ceres/ceres.h>

#include <algorithm>
#include <thread>

namespace rgm {

// Threads for a Ceres problem: one under kMinResidualsForThreads residuals
// (COLMAP's rule and figure for its bundle adjustment,
// --Mapper.ba_min_num_residuals_for_multi_threading), every core above.
// Measured on this 2-core machine, the global path's solves of Herz-Jesus-P25
// every 3rd (8-10 thousand residuals): positioning 0.38 s on one thread
// against 0.32-0.65 s on two, the bundle adjustment 0.24 s against 0.19-0.38,
// the two-thread figure the larger in about half the runs; Herz-Jesus-P25
// 0.69 / 0.79 s against 0.90 / 0.96. On the 100-image scaling collection,
// above the bound, each within 10 % either way (BENCHMARKS.md, "Against COLMAP 4.2").
constexpr int kMinResidualsForThreads = 50000;
inline int SolverThreads(const ceres::Problem& problem) {
  if (problem.NumResiduals() < kMinResidualsForThreads) return 1;
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

// Sparse normal Cholesky (SolverThreads), quiet, to the given tolerance.
inline ceres::Solver::Summary SolveAveraging(ceres::Problem* problem, int max_iterations, double tolerance) {
  ceres::Solver::Options so;
  so.max_num_iterations = max_iterations;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.num_threads = SolverThreads(*problem);
  so.function_tolerance = tolerance;
  so.parameter_tolerance = tolerance;
  ceres::Solver::Summary summary;
  ceres::Solve(so, problem, &summary);
  return summary;
}

}  // namespace rgm
