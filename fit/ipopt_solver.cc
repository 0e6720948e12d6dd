// SolveWithIpopt: the least-squares problem of least_squares.h as an Ipopt
// TNLP (objective 1/2 |r|^2, exact gradient J^T r, Gauss-Newton Hessian
// J^T J), solved with MUMPS.
#include "fit/ipopt_solver.h"

#include <IpIpoptApplication.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <string>

namespace chambercal {
namespace {

using Ipopt::Index;
using Ipopt::Number;

// The one place where Ipopt's status codes become ours.
SolverTermination MapStatus(Ipopt::SolverReturn status) {
  switch (status) {
    case Ipopt::SUCCESS:
      return SolverTermination::kConverged;
    case Ipopt::STOP_AT_ACCEPTABLE_POINT:
      return SolverTermination::kAcceptable;
    case Ipopt::MAXITER_EXCEEDED:
      return SolverTermination::kMaxIterations;
    case Ipopt::CPUTIME_EXCEEDED:
      return SolverTermination::kMaxTime;
    case Ipopt::STOP_AT_TINY_STEP:
      return SolverTermination::kTinyStep;
    case Ipopt::LOCAL_INFEASIBILITY:
      return SolverTermination::kInfeasible;
    case Ipopt::DIVERGING_ITERATES:
      return SolverTermination::kDiverging;
    case Ipopt::RESTORATION_FAILURE:
    case Ipopt::ERROR_IN_STEP_COMPUTATION:
    case Ipopt::INVALID_NUMBER_DETECTED:
      return SolverTermination::kNumericalFailure;
    case Ipopt::TOO_FEW_DEGREES_OF_FREEDOM:
    case Ipopt::INVALID_OPTION:
      return SolverTermination::kInvalidProblem;
    default:
      return SolverTermination::kInternalError;
  }
}

class LeastSquaresTnlp : public Ipopt::TNLP {
 public:
  LeastSquaresTnlp(const LeastSquaresProblem& p, std::vector<double>* x, bool scale)
      : p_(p), x_(x), scale_(scale) {
    // Hessian pattern of J^T J (lower triangle): for every residual row, all
    // pairs of its Jacobian entries; an entry of the pattern is numbered when
    // first met. The entries of each row, in order (CSR).
    const size_t rows = static_cast<size_t>(p.num_residuals), nnz = p.jac_rows.size();
    std::vector<int> row_start(rows + 1, 0), row_entries(nnz);
    for (size_t k = 0; k < nnz; ++k) ++row_start[static_cast<size_t>(p.jac_rows[k]) + 1];
    for (size_t r = 0; r < rows; ++r) row_start[r + 1] += row_start[r];
    std::vector<int> fill(row_start.begin(), row_start.end() - 1);
    for (size_t k = 0; k < nnz; ++k) row_entries[fill[p.jac_rows[k]]++] = static_cast<int>(k);
    // Pattern entry of (column a, column b): a table for the problems fit
    // solves (12 to a few hundred parameters), a map beyond.
    const size_t n = static_cast<size_t>(p.num_params);
    const bool dense = n <= 512;
    std::vector<int> table(dense ? n * n : 0, -1);
    std::map<std::pair<int, int>, int> sparse;
    for (size_t r = 0; r < rows; ++r) {
      for (int i = row_start[r]; i < row_start[r + 1]; ++i) {
        const int a = row_entries[i];
        for (int j = row_start[r]; j < row_start[r + 1]; ++j) {
          const int b = row_entries[j];
          const int ca = p.jac_cols[a], cb = p.jac_cols[b];
          if (ca < cb) continue;
          int& entry = dense ? table[static_cast<size_t>(ca) * n + static_cast<size_t>(cb)]
                             : sparse.try_emplace({ca, cb}, -1).first->second;
          if (entry < 0) {
            entry = static_cast<int>(hess_rows_.size());
            hess_rows_.push_back(ca);
            hess_cols_.push_back(cb);
          }
          pairs_.push_back({a, b, entry});
        }
      }
    }
    r_.resize(static_cast<size_t>(p.num_residuals));
    jac_.resize(p.jac_rows.size());
  }

  Ipopt::SolverReturn status() const { return status_; }
  double final_cost() const { return final_cost_; }
  double initial_cost() const { return initial_cost_; }

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override {
    n = p_.num_params;
    m = 0;
    nnz_jac_g = 0;
    nnz_h_lag = static_cast<Index>(hess_rows_.size());
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index, Number*, Number*) override {
    for (Index i = 0; i < n; ++i) {
      x_l[i] = p_.lower.empty() ? -kInfiniteBound : p_.lower[i];
      x_u[i] = p_.upper.empty() ? kInfiniteBound : p_.upper[i];
    }
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool, Number*, Number*, Index, bool,
                          Number*) override {
    if (init_x) std::copy(x_->begin(), x_->begin() + n, x);
    return true;
  }

  bool get_scaling_parameters(Number& obj_scaling, bool& use_x_scaling, Index n, Number* x_scaling,
                              bool& use_g_scaling, Index, Number*) override {
    obj_scaling = 1;
    use_g_scaling = false;
    use_x_scaling = false;
    if (!scale_) return true;
    // Column norms of the Jacobian at the start point; Ipopt then solves for
    // x_scaling * x.
    std::vector<double> col(static_cast<size_t>(n), 0.0);
    if (!p_.evaluate(x_->data(), r_.data(), jac_.data())) return true;
    for (size_t k = 0; k < jac_.size(); ++k) col[p_.jac_cols[k]] += jac_[k] * jac_[k];
    // The objective is scaled to about 1 at the start: the scaled gradient
    // can then reach `tol` above the round-off floor of the line search,
    // sqrt(eps * f) in unscaled units (a chi-square of 100 stalls at a
    // gradient of 1e-7 otherwise, 1e-7 sigma from the optimum).
    double f0 = 0;
    for (double v : r_) f0 += 0.5 * v * v;
    if (std::isfinite(f0) && f0 > 1) obj_scaling = 1.0 / f0;
    for (Index i = 0; i < n; ++i) {
      const double c = std::sqrt(col[static_cast<size_t>(i)]);
      x_scaling[i] = std::isfinite(c) && c > 0 ? c : 1.0;
    }
    use_x_scaling = true;
    valid_ = false;  // the cache holds the start point, not Ipopt's current x
    return true;
  }

  bool eval_f(Index, const Number* x, bool new_x, Number& obj_value) override {
    if (!Update(x, new_x, false)) return false;
    double s = 0;
    for (double v : r_) s += v * v;
    obj_value = 0.5 * s;
    if (!have_initial_) {
      initial_cost_ = obj_value;
      have_initial_ = true;
    }
    return true;
  }

  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* grad_f) override {
    if (!Update(x, new_x, true)) return false;
    std::fill(grad_f, grad_f + n, 0.0);
    for (size_t k = 0; k < jac_.size(); ++k) grad_f[p_.jac_cols[k]] += jac_[k] * r_[p_.jac_rows[k]];
    return true;
  }

  bool eval_g(Index, const Number*, bool, Index, Number*) override { return true; }
  bool eval_jac_g(Index, const Number*, bool, Index, Index, Index*, Index*, Number*) override {
    return true;
  }

  bool eval_h(Index, const Number* x, bool new_x, Number obj_factor, Index, const Number*, bool,
              Index, Index* iRow, Index* jCol, Number* values) override {
    if (values == nullptr) {
      for (size_t k = 0; k < hess_rows_.size(); ++k) {
        iRow[k] = hess_rows_[k];
        jCol[k] = hess_cols_[k];
      }
      return true;
    }
    if (!Update(x, new_x, true)) return false;
    std::fill(values, values + hess_rows_.size(), 0.0);
    for (const Pair& pr : pairs_) values[pr.hess] += obj_factor * jac_[pr.a] * jac_[pr.b];
    return true;
  }

  void finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number*,
                         const Number*, Index, const Number*, const Number*, Number obj_value,
                         const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    status_ = status;
    final_cost_ = obj_value;
    std::copy(x, x + n, x_->begin());
  }

 private:
  struct Pair {
    int a, b, hess;
  };

  // Residuals at x, and the Jacobian when `need_jac` (line-search trial
  // points only need the residuals).
  bool Update(const Number* x, bool new_x, bool need_jac) {
    if (new_x || !valid_) {
      valid_ = p_.evaluate(x, r_.data(), need_jac ? jac_.data() : nullptr);
      have_jac_ = need_jac;
    } else if (need_jac && !have_jac_) {
      valid_ = p_.evaluate(x, r_.data(), jac_.data());
      have_jac_ = true;
    }
    if (valid_) {
      for (double v : r_) valid_ = valid_ && std::isfinite(v);
    }
    return valid_;
  }

  const LeastSquaresProblem& p_;
  std::vector<double>* x_;
  std::vector<Pair> pairs_;
  std::vector<Index> hess_rows_, hess_cols_;
  std::vector<double> r_, jac_;
  bool valid_ = false;
  bool have_jac_ = false;
  bool scale_ = true;
  bool have_initial_ = false;
  double initial_cost_ = 0, final_cost_ = 0;
  Ipopt::SolverReturn status_ = Ipopt::UNASSIGNED;
};

// A fresh IpoptApplication (its own options list and journalist) that shares
// one registry of Ipopt's options per thread: the default constructor
// registers all of them again for every solve, although they never change.
Ipopt::SmartPtr<Ipopt::IpoptApplication> NewIpoptApplication() {
  thread_local const Ipopt::SmartPtr<Ipopt::RegisteredOptions> registry = [] {
    Ipopt::SmartPtr<Ipopt::RegisteredOptions> r = new Ipopt::RegisteredOptions();
    Ipopt::IpoptApplication::RegisterAllIpoptOptions(r);
    return r;
  }();
  Ipopt::SmartPtr<Ipopt::Journalist> journalist = new Ipopt::Journalist();
  Ipopt::SmartPtr<Ipopt::OptionsList> options = new Ipopt::OptionsList();
  options->SetJournalist(journalist);
  options->SetRegisteredOptions(registry);
  return new Ipopt::IpoptApplication(registry, options, journalist);
}

}  // namespace

void SolveWithIpopt(const SolverOptions& options, const LeastSquaresProblem& problem,
                    std::vector<double>* x, SolverSummary* summary) {
  Ipopt::SmartPtr<LeastSquaresTnlp> tnlp =
      new LeastSquaresTnlp(problem, x, options.scale_parameters);
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = NewIpoptApplication();
  auto opts = app->Options();
  opts->SetIntegerValue("print_level", 0);
  if (!options.log_file.empty()) {
    opts->SetStringValue("output_file", options.log_file);
    opts->SetIntegerValue("file_print_level", 5);
  }
  opts->SetStringValue("nlp_scaling_method",
                       options.scale_parameters ? "user-scaling" : "gradient-based");
  opts->SetStringValue("sb", "yes");
  opts->SetIntegerValue("max_iter", options.max_iterations);
  opts->SetNumericValue("tol", options.tolerance);
  opts->SetNumericValue("acceptable_tol", options.acceptable_tolerance);
  opts->SetNumericValue("max_cpu_time", options.max_cpu_time_s);
  opts->SetStringValue("hessian_approximation", "exact");
  opts->SetStringValue("linear_solver", "mumps");
  // The problems have bounds only (no constraints), so a second-order
  // correction has no constraint violation to correct; Ipopt 3.11 would still
  // solve the KKT system for one after each rejected trial point.
  opts->SetIntegerValue("max_soc", 0);
  if (options.start_is_near_optimum) {
    // The barrier starts small and the start point is not pushed away from
    // the bounds, so Ipopt verifies and polishes the start instead of
    // re-solving from the central path. The bound multipliers start at
    // mu / slack rather than 1: with 1 the complementarity of a start far
    // inside its bounds is that distance, and Ipopt would spend iterations
    // bringing the multipliers down at a start that already is the optimum.
    opts->SetStringValue("mu_strategy", "monotone");
    opts->SetNumericValue("mu_init", 1e-9);
    opts->SetNumericValue("bound_push", 1e-9);
    opts->SetNumericValue("bound_frac", 1e-9);
    opts->SetStringValue("bound_mult_init_method", "mu-based");
  } else {
    opts->SetStringValue("mu_strategy", "adaptive");
  }
  opts->SetNumericValue("nlp_lower_bound_inf", -kInfiniteBound * 0.99);
  opts->SetNumericValue("nlp_upper_bound_inf", kInfiniteBound * 0.99);
  // "" reads no options file: an ipopt.opt in the working directory (which
  // Initialize() reads by default) must not change chambercal's results or
  // make it print.
  if (app->Initialize("") != Ipopt::Solve_Succeeded) {
    summary->termination = SolverTermination::kInternalError;
    summary->message = "Ipopt failed to initialise";
    return;
  }
  const Ipopt::ApplicationReturnStatus rc = app->OptimizeTNLP(tnlp);
  summary->termination = MapStatus(tnlp->status());
  if (tnlp->status() == Ipopt::UNASSIGNED) {
    summary->termination = SolverTermination::kInternalError;
    summary->message = "Ipopt returned status " + std::to_string(static_cast<int>(rc));
  } else {
    summary->message.clear();
  }
  Ipopt::SmartPtr<Ipopt::SolveStatistics> stats = app->Statistics();
  if (Ipopt::IsValid(stats)) summary->iterations = stats->IterationCount();
  summary->initial_cost = tnlp->initial_cost();
  summary->final_cost = tnlp->final_cost();
}

}  // namespace chambercal
