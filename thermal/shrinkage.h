// Empirical-Bayes shrinkage of a linear(ised) Gaussian estimate: the
// JointOptions::Selection::kEmpiricalBayes rule of the joint refinement
// (thermal/joint_fit.h).
#pragma once

#include <Eigen/Core>
#include <vector>

namespace chambercal {

// Empirical-Bayes shrinkage of a linear(ised) Gaussian estimate (the
// kEmpiricalBayes selection): `estimate` c with information `information` H
// (covariance V = inv(H)); coefficient i with group[i] >= 0 has the prior
// N(0, tau_g^2) with g = group[i], the others a flat prior. The tau_g^2
// maximise the marginal likelihood of the penalised estimates, c_G ~ N(0,
// V_GG + diag(tau^2)), by coordinate search over the groups in
// log10(tau_g^2 / error_variance_g) (a 0.25-decade grid over -3..10 and 0,
// then golden section to 0.002 decades). Throws Error(kNumerical) when H is
// not positive definite.
struct ShrinkageResult {
  Eigen::VectorXd mean;                // posterior mean, inv(H + L) H c (0 where tau = 0)
  Eigen::MatrixXd covariance;          // posterior covariance inv(H + L) (0 rows where tau = 0)
  std::vector<double> prior_variance;  // tau_g^2 per group
  std::vector<double> error_variance;  // mean V_ii over the group
  double effective_coefficients = 0;   // tr(inv(H + L) H)
};
ShrinkageResult EmpiricalBayesShrinkage(const Eigen::MatrixXd& information,
                                        const Eigen::VectorXd& estimate,
                                        const std::vector<int>& group);

}  // namespace chambercal
