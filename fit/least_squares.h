// A bound-constrained nonlinear least-squares problem solved by Ipopt, behind
// the project's own types (no Ipopt header leaks out of ipopt_solver.cc).
//
//   minimise  f(x) = 1/2 * sum_i r_i(x)^2   subject to  lower <= x <= upper
//
// The caller supplies the residuals and the exact Jacobian with a fixed
// sparsity pattern. Ipopt gets the exact gradient J^T r and, as Hessian of the
// Lagrangian, the Gauss-Newton matrix J^T J (lower triangle, sparse): exact
// for the zero-residual part, which dominates in calibration problems where
// the residuals are sensor noise.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace chambercal {

struct LeastSquaresProblem {
  int num_params = 0;
  int num_residuals = 0;
  // Jacobian sparsity: entry k is d r[jac_rows[k]] / d x[jac_cols[k]].
  std::vector<int> jac_rows, jac_cols;
  // Bounds per parameter; empty means unbounded. Use +-kInfiniteBound for a
  // free side.
  std::vector<double> lower, upper;
  // Evaluates residuals (size num_residuals) and, when jac_values is non-null,
  // the Jacobian values in the order of jac_rows/jac_cols. Returns false when
  // x is outside the domain (Ipopt then shortens the step).
  std::function<bool(const double* x, double* residuals, double* jac_values)> evaluate;
};

inline constexpr double kInfiniteBound = 1e20;

struct SolverOptions {
  // Ipopt `max_iter`: iteration limit.
  int max_iterations = 200;
  // Ipopt `tol`: converged when the scaled optimality error (dual
  // infeasibility, complementarity) is below it. With scale_parameters the
  // dual infeasibility is the gradient of the objective (divided by its
  // start value) in parameters scaled to unit Jacobian columns, so 1e-7
  // leaves the estimate within ~1e-7 standard deviations of the optimum;
  // tighter values fall below the round-off of problems with integrated
  // rotations (the line search then stalls: ~ sqrt(eps * f) at f ~ 100).
  double tolerance = 1e-7;
  // Ipopt `acceptable_tol`: reported as "acceptable" (usable, flagged) when
  // the error stays below it for 15 iterations but `tolerance` is not reached.
  double acceptable_tolerance = 1e-6;
  // Ipopt `max_cpu_time` [s]: limit on the CPU time of one solve (the user
  // time of the process, as Ipopt measures it).
  double max_cpu_time_s = 60;
  // The start point is (close to) the optimum, e.g. from a closed-form
  // solve: start the barrier parameter at 1e-9 and keep the start point
  // where it is (Ipopt mu_init, bound_push, bound_frac), so Ipopt confirms and
  // polishes it instead of re-solving from the central path.
  bool start_is_near_optimum = false;
  // Check the analytic Jacobian against central finite differences at the
  // start point before solving; the number of mismatching entries is returned
  // in SolverSummary::derivative_check_errors.
  bool check_derivatives = false;
  // Mismatch criterion: |fd - analytic| > tolerance * max(1, |fd|).
  double derivative_check_tolerance = 1e-5;
  // Scale every parameter by the norm of its Jacobian column at the start
  // point (Ipopt user scaling), so that `tolerance` means the same for
  // parameters in counts and in radians: the scaled gradient is J_s^T r with
  // unit-norm columns, i.e. a correlation of each column with the residuals.
  // The objective is then also divided by its start value when that exceeds
  // 1, so that `tolerance` sits above the round-off floor of the line search.
  bool scale_parameters = true;
  // When non-empty, Ipopt writes its iteration log to this file (print level
  // 5), for diagnosing convergence; nothing is printed otherwise.
  std::string log_file;
};

enum class SolverTermination {
  kConverged,   // tolerance reached
  kAcceptable,  // only acceptable_tolerance reached
  kMaxIterations,
  kMaxTime,
  kTinyStep,  // search direction too small: usually converged to noise level
  kInfeasible,
  kDiverging,
  kNumericalFailure,
  kInvalidProblem,
  kInternalError,
};

struct SolverSummary {
  SolverTermination termination = SolverTermination::kInternalError;
  std::string message = "solver did not run";
  int iterations = 0;
  double initial_cost = 0;
  double final_cost = 0;
  int derivative_check_errors = 0;
  bool IsSolutionUsable() const {
    return termination == SolverTermination::kConverged ||
           termination == SolverTermination::kAcceptable ||
           termination == SolverTermination::kTinyStep;
  }
  // Stable short name of the termination ("converged", "max_iterations", ...).
  std::string Status() const;
  std::string BriefReport() const;
};

// Compares the analytic Jacobian with central differences at x; returns the
// number of entries that differ by more than relative_tolerance * max(1, |fd|),
// or -1 when the problem cannot be evaluated there.
int CheckJacobian(const LeastSquaresProblem& problem, const std::vector<double>& x,
                  double relative_tolerance);

// Solves `problem` from the start point in `x` (size num_params), overwriting
// it with the solution. Never throws for solver failures: they are reported in
// the summary. Throws chambercal::Error(kInternal) for an inconsistent problem.
SolverSummary SolveLeastSquares(const SolverOptions& options, const LeastSquaresProblem& problem,
                                std::vector<double>* x);

}  // namespace chambercal
