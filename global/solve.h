// The Ceres solve shared by rotation and position averaging.
#pragma once

#include <ceres/ceres.h>

#include <thread>

namespace rgm {

// Sparse normal Cholesky on every core, quiet, to the given tolerance.
inline ceres::Solver::Summary SolveAveraging(ceres::Problem* problem, int max_iterations, double tolerance) {
  ceres::Solver::Options so;
  so.max_num_iterations = max_iterations;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.num_threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  so.function_tolerance = tolerance;
  so.parameter_tolerance = tolerance;
  ceres::Solver::Summary summary;
  ceres::Solve(so, problem, &summary);
  return summary;
}

}  // namespace rgm
