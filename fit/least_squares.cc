#include "fit/least_squares.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>

#include "core/error.h"
#include "fit/ipopt_solver.h"

namespace chambercal {

int CheckJacobian(const LeastSquaresProblem& problem, const std::vector<double>& x,
                  double relative_tolerance) {
  const auto m = static_cast<size_t>(problem.num_residuals);
  std::vector<double> r0(m), rp(m), rm(m), jac(problem.jac_rows.size());
  if (!problem.evaluate(x.data(), r0.data(), jac.data())) return -1;
  // Dense analytic Jacobian, column by column against central differences.
  std::vector<std::vector<double>> dense(static_cast<size_t>(problem.num_params),
                                         std::vector<double>(m, 0.0));
  for (size_t k = 0; k < jac.size(); ++k) dense[problem.jac_cols[k]][problem.jac_rows[k]] += jac[k];
  int errors = 0;
  std::vector<double> xp = x, xm = x;
  for (int j = 0; j < problem.num_params; ++j) {
    const double h = 1e-6 * std::max(1.0, std::abs(x[j]));
    xp[j] = x[j] + h;
    xm[j] = x[j] - h;
    const bool ok = problem.evaluate(xp.data(), rp.data(), nullptr) &&
                    problem.evaluate(xm.data(), rm.data(), nullptr);
    xp[j] = xm[j] = x[j];
    if (!ok) return -1;
    for (size_t i = 0; i < m; ++i) {
      const double fd = (rp[i] - rm[i]) / (2 * h);
      const double an = dense[j][i];
      if (std::abs(fd - an) > relative_tolerance * std::max(1.0, std::abs(fd))) ++errors;
    }
  }
  return errors;
}

std::string SolverSummary::Status() const {
  switch (termination) {
    case SolverTermination::kConverged:
      return "converged";
    case SolverTermination::kAcceptable:
      return "acceptable";
    case SolverTermination::kMaxIterations:
      return "max_iterations";
    case SolverTermination::kMaxTime:
      return "max_time";
    case SolverTermination::kTinyStep:
      return "tiny_step";
    case SolverTermination::kInfeasible:
      return "infeasible";
    case SolverTermination::kDiverging:
      return "diverging";
    case SolverTermination::kNumericalFailure:
      return "numerical_failure";
    case SolverTermination::kInvalidProblem:
      return "invalid_problem";
    case SolverTermination::kInternalError:
      return "internal_error";
  }
  return "internal_error";
}

std::string SolverSummary::BriefReport() const {
  std::ostringstream s;
  s << "Ipopt " << Status() << " after " << iterations << " iterations, cost " << initial_cost
    << " -> " << final_cost;
  if (!message.empty()) s << " (" << message << ")";
  return s.str();
}

SolverSummary SolveLeastSquares(const SolverOptions& options, const LeastSquaresProblem& problem,
                                std::vector<double>* x) {
  if (problem.num_params <= 0 || static_cast<int>(x->size()) != problem.num_params ||
      problem.jac_rows.size() != problem.jac_cols.size() || !problem.evaluate ||
      (!problem.lower.empty() && static_cast<int>(problem.lower.size()) != problem.num_params) ||
      (!problem.upper.empty() && static_cast<int>(problem.upper.size()) != problem.num_params)) {
    throw Error(ErrorKind::kInternal, "inconsistent least-squares problem definition");
  }
  for (size_t k = 0; k < problem.jac_rows.size(); ++k) {
    if (problem.jac_rows[k] < 0 || problem.jac_rows[k] >= problem.num_residuals ||
        problem.jac_cols[k] < 0 || problem.jac_cols[k] >= problem.num_params) {
      throw Error(ErrorKind::kInternal, "Jacobian pattern entry out of range");
    }
  }
  SolverSummary summary;
  if (options.check_derivatives) {
    summary.derivative_check_errors =
        CheckJacobian(problem, *x, options.derivative_check_tolerance);
  }
  SolveWithIpopt(options, problem, x, &summary);
  return summary;
}

}  // namespace chambercal
