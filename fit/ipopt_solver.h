// The Ipopt back end of SolveLeastSquares (least_squares.h). Only
// ipopt_solver.cc includes Ipopt headers; the rest of chambercal sees the
// problem, options and summary types of least_squares.h.
#pragma once

#include <vector>

#include "fit/least_squares.h"

namespace chambercal {

// Solves `problem` (already checked by SolveLeastSquares) with Ipopt from the
// start point in `x`, overwriting it with the solution; fills every field of
// `summary` but derivative_check_errors. Solver failures are reported in the
// summary, not thrown.
void SolveWithIpopt(const SolverOptions& options, const LeastSquaresProblem& problem,
                    std::vector<double>* x, SolverSummary* summary);

}  // namespace chambercal
