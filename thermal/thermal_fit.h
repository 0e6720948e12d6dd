// Two-stage temperature model: each of the 24 per-plateau parameters
// regressed on temperature as a polynomial in (temp_c - t_ref_c).
//
// Generalised least squares with the per-plateau variances (diagonal of the
// fit's covariance) as weights; the order of each parameter is chosen by a
// stated criterion; the coefficient covariance gives a confidence band at
// every temperature (ParamPolynomial::StdDev).
#pragma once

#include <string>
#include <vector>

#include "core/artifacts.h"

namespace chambercal {

struct ThermalOptions {
  // Reference temperature [degC] of the polynomials: 25 degC, the datasheet
  // convention, so c0 is the value a datasheet quotes.
  double t_ref_c = 25.0;
  // Highest polynomial order tried; also limited by the number of plateaus
  // (order <= plateaus - 2 so that every candidate keeps a degree of freedom).
  int max_order = 3;
  // kAicc: minimise the corrected Akaike criterion chi2 + 2k + 2k(k+1)/(n-k-1)
  // (k = order + 1, n = plateaus; chi2 with the known variances).
  // kLeaveOneOut: minimise the weighted leave-one-plateau-out prediction error.
  enum class Criterion { kAicc, kLeaveOneOut };
  Criterion criterion = Criterion::kAicc;
  // Scale a parameter's coefficient covariance by chi2/dof when that exceeds
  // 1 (the scatter between plateaus is larger than the per-plateau error bars
  // explain, e.g. hysteresis), so the band never understates the error.
  bool inflate_by_chi2 = true;
  // Plateaus whose fit did not converge are left out (and listed in the
  // summary); with false the stage refuses them.
  bool skip_unconverged = true;
};

struct ThermalSummary {
  int plateaus_used = 0;
  std::vector<int> plateaus_skipped;
  // Chosen order per sensor and parameter, and leave-one-out RMS.
  std::array<std::array<int, kNumParams>, 2> order{};
  std::string BriefReport() const;
};

// Weighted polynomial fit of one parameter: values y at temperatures
// (t - t_ref) with standard deviations sd. Order fixed.
ParamPolynomial FitPolynomial(const std::vector<double>& dt, const std::vector<double>& y,
                              const std::vector<double>& sd, int order, bool inflate_by_chi2);

// Leave-one-out prediction RMS of a fixed-order weighted fit (unweighted RMS
// of the prediction errors at the left-out points, in the parameter's units);
// `weighted` receives the weighted sum of squared normalised errors.
double LeaveOneOutRms(const std::vector<double>& dt, const std::vector<double>& y,
                      const std::vector<double>& sd, int order, double* weighted);

ThermalModel FitThermalModel(const ThermalOptions& options, const FitArtifact& fit,
                             ThermalSummary* summary);

}  // namespace chambercal
