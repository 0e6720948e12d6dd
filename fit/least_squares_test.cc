#include "fit/least_squares.h"

#include <gtest/gtest.h>

#include <cmath>

namespace chambercal {
namespace {

// Fits y = a * exp(b * t) to exact data: the solution is known exactly.
LeastSquaresProblem ExponentialProblem(std::vector<double>* t, std::vector<double>* y,
                                       bool wrong_jacobian = false) {
  for (int i = 0; i < 20; ++i) {
    t->push_back(0.1 * i);
    y->push_back(2.0 * std::exp(-1.5 * t->back()));
  }
  LeastSquaresProblem p;
  p.num_params = 2;
  p.num_residuals = 20;
  for (int i = 0; i < 20; ++i) {
    p.jac_rows.insert(p.jac_rows.end(), {i, i});
    p.jac_cols.insert(p.jac_cols.end(), {0, 1});
  }
  p.evaluate = [t, y, wrong_jacobian](const double* x, double* r, double* jac) {
    for (int i = 0; i < 20; ++i) {
      const double e = std::exp(x[1] * (*t)[i]);
      r[i] = x[0] * e - (*y)[i];
      if (jac) {
        jac[2 * i] = e;
        jac[2 * i + 1] = (wrong_jacobian ? 1.1 : 1.0) * x[0] * (*t)[i] * e;
      }
    }
    return true;
  };
  return p;
}

TEST(LeastSquares, SolvesExactProblem) {
  std::vector<double> t, y;
  const LeastSquaresProblem p = ExponentialProblem(&t, &y);
  std::vector<double> x = {1.0, 0.0};
  const SolverSummary s = SolveLeastSquares(SolverOptions{}, p, &x);
  EXPECT_TRUE(s.IsSolutionUsable()) << s.BriefReport();
  EXPECT_NEAR(x[0], 2.0, 1e-6);
  EXPECT_NEAR(x[1], -1.5, 1e-6);
  EXPECT_GT(s.iterations, 0);
  EXPECT_LT(s.final_cost, 1e-12);
}

TEST(LeastSquares, RespectsBounds) {
  std::vector<double> t, y;
  LeastSquaresProblem p = ExponentialProblem(&t, &y);
  p.lower = {-kInfiniteBound, -1.0};
  p.upper = {kInfiniteBound, 0.0};
  std::vector<double> x = {1.0, -0.5};
  const SolverSummary s = SolveLeastSquares(SolverOptions{}, p, &x);
  EXPECT_TRUE(s.IsSolutionUsable()) << s.BriefReport();
  EXPECT_NEAR(x[1], -1.0, 1e-6);  // pinned at the bound
}

TEST(LeastSquares, ReportsIterationLimit) {
  std::vector<double> t, y;
  const LeastSquaresProblem p = ExponentialProblem(&t, &y);
  std::vector<double> x = {1.0, 0.0};
  SolverOptions o;
  o.max_iterations = 1;
  const SolverSummary s = SolveLeastSquares(o, p, &x);
  EXPECT_EQ(s.termination, SolverTermination::kMaxIterations);
  EXPECT_FALSE(s.IsSolutionUsable());
  EXPECT_EQ(s.Status(), "max_iterations");
}

TEST(LeastSquares, DerivativeCheckerFindsWrongJacobian) {
  std::vector<double> t, y, t2, y2;
  const LeastSquaresProblem good = ExponentialProblem(&t, &y);
  const LeastSquaresProblem bad = ExponentialProblem(&t2, &y2, true);
  EXPECT_EQ(CheckJacobian(good, {1.0, -0.5}, 1e-6), 0);
  EXPECT_GT(CheckJacobian(bad, {1.0, -0.5}, 1e-6), 0);
}

}  // namespace
}  // namespace chambercal
