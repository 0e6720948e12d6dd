// Robust loss for pose-level residuals, applied by iteratively reweighted
// least squares (IRLS): each pass solves the weighted problem with Ipopt,
// then every training pose gets the weight w(rho) of its residual.
//
// rho is a pose's residual in units of its standard deviation: the RMS of
// its whitened residual components, sqrt(chi2_pose / components), so that
// rho ~ 1 for an inlier whatever the number of components (3 for a known-
// orientation pose, 1 for a gravity-norm residual, 2 for a gravity-direction
// residual after a motion).
//
//   Huber:  w = 1                  for rho <= c,   c / rho     beyond
//   Cauchy: w = 1 / (1 + (rho / c)^2)
//
// with c = scale_sigma. IRLS with these weights converges to a stationary
// point of the Huber / Cauchy cost (Holland & Welsch 1977).
#pragma once

#include <string>
#include <vector>

namespace chambercal {

struct RobustLossOptions {
  enum class Type { kNone, kHuber, kCauchy };
  // kNone: plain (maximum-likelihood) least squares.
  Type type = Type::kNone;
  // c above, in standard deviations of the pose residual. 3 keeps an inlier
  // pose at full weight with probability > 99 % (chi-square with 3 d.o.f.
  // exceeds 3 * 3^2 = 27 with probability 6e-6).
  double scale_sigma = 3.0;
  // Most IRLS passes (each one Ipopt solve).
  int max_iterations = 20;
  // IRLS stops when no weight changes by more than this between passes.
  double weight_tolerance = 1e-4;
  // A pose is listed as an outlier when rho > outlier_threshold_sigma, with
  // or without a robust loss. 5 sigma: for an inlier the chance is
  // P(chi2_3 > 75) = 5e-16 per pose.
  double outlier_threshold_sigma = 5.0;
  // Divide rho by a robust estimate of the residuals' scale before the
  // weights and the outlier test, when that scale exceeds 1: the median rho
  // of the training residuals over its value for Gaussian noise (see
  // ResidualScale). Real data whose residuals all exceed the noise model
  // (unmodelled effects) then do not count as outliers one by one; on data
  // the model describes the scale is ~1 and nothing changes.
  bool estimate_scale = true;
};

// max(1, median(rho) / m_d) for residuals with `components` components each,
// m_d = sqrt(median(chi2_d) / d): 0.6745 (d = 1), 0.8326 (2), 0.8881 (3);
// 1 when fewer than 5 values or estimate_scale is off.
double ResidualScale(const RobustLossOptions& options, std::vector<double> rho, int components);

// IRLS weight w(rho) in [0, 1].
double RobustWeight(const RobustLossOptions& options, double rho);

// "none", "huber", "cauchy".
const char* RobustLossName(RobustLossOptions::Type type);
// Parses the names above; false otherwise.
bool ParseRobustLossName(const std::string& name, RobustLossOptions::Type* type);

}  // namespace chambercal
