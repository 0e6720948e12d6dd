// Two-stage temperature model: each of the 24 per-plateau parameters
// regressed on temperature as a polynomial in (temp_c - t_ref_c).
//
// Per parameter, generalised least squares over the plateaus: the plateaus
// are independent, so with the per-plateau variances (diagonal of each fit's
// covariance) as weights the GLS estimate is the weighted fit
//
//   c = argmin sum_p (y_p - sum_k c_k dT_p^k)^2 / var_p ,   dT_p = temp_c_p - t_ref_c,
//
// with coefficient covariance (A^T W A)^-1. The order of each parameter is
// chosen by a stated criterion (ThermalOptions::Criterion). The coefficients
// of different parameters are correlated through the per-plateau covariances
// (k_x and b_x from the same poses); their joint covariance
// G_i diag_p(Cov_p(i, j)) G_j^T (G_i the linear map from plateau values to
// coefficients of parameter i) is stored in ThermalModel::coeff_covariance,
// so that the band of any derived quantity (a compensated output) can be
// propagated.
//
// Hysteresis: when the sweep has heating and cooling plateaus, each branch is
// fitted on its own and the heating-minus-cooling difference of every
// parameter is reported with its z-score at the temperatures both branches
// cover (ThermalModel::hysteresis). Which plateaus the written model uses is
// an option (both branches pooled by default).
#pragma once

#include <array>
#include <optional>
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
  // kAic: minimise Akaike's criterion for known variances,
  // chi2 + 2k (k = order + 1, chi2 with the per-plateau variances; equal to
  // Mallows' Cp): with known variances chi2 + 2k is an unbiased estimate of
  // the expected prediction chi2 at new plateaus, so no small-sample
  // correction applies (the per-plateau variances come from thousands of
  // samples and are known for this purpose).
  // kAicc: chi2 + 2k + 2k(k+1)/(n-k-1), the small-sample correction derived
  // for an unknown, estimated variance; with n ~ 10 plateaus it asks a cubic
  // term to improve chi2 by > 6 (|z| > 2.4) and drops real curvature, which
  // biases the model beyond its band at the ends of the range.
  // kLeaveOneOut: minimise the weighted leave-one-plateau-out prediction
  // error sum_p e_p^2 / (var_p + var_pred_p).
  // Every criterion only considers orders that leave a degree of freedom
  // (kAicc: n - k - 1 > 0).
  enum class Criterion { kAic, kAicc, kLeaveOneOut };
  Criterion criterion = Criterion::kAic;
  // >= 0: no selection, every parameter gets this order (limited to
  // plateaus - 1); -1: select by `criterion`.
  int fixed_order = -1;
  // When set: the order of every parameter (per sensor, eq. 5 order; each
  // limited to plateaus - 1), e.g. the orders chosen for a reference unit of
  // the same part, so that a batch shares one model structure. Takes
  // precedence over fixed_order and the criterion.
  std::optional<std::array<std::array<int, kNumParams>, 2>> orders;
  // Scale a parameter's coefficient covariance by chi2/dof when that exceeds
  // 1 (the scatter between plateaus is larger than the per-plateau error bars
  // explain, e.g. hysteresis), so the band never understates the error.
  bool inflate_by_chi2 = true;
  // Plateaus whose fit did not converge are left out (and listed in the
  // summary); with false the stage refuses them.
  bool skip_unconverged = true;

  // Which plateaus the written model is fitted to: both branches (kPooled),
  // or only the heating or only the cooling branch (PlateauFit::direction).
  using Branch = ModelBranch;
  Branch branch = Branch::kPooled;
  // The plateau labelled "first" has an unknown thermal history. With true it
  // joins the branch of the plateau after it (a sweep that starts cold and
  // heats makes it the cold end of the heating branch); with false it is in
  // no branch (it stays in the pooled model).
  bool first_joins_next_branch = true;
  // Fit both branches and write the hysteresis report when each has at least
  // 2 plateaus and their temperature ranges overlap.
  bool hysteresis = true;
  // A parameter's hysteresis is reported significant when |z| exceeds this at
  // any overlap temperature. 4: with 24 parameters at up to ~5 overlap
  // temperatures (~120 tests) the chance of a false alarm on a unit without
  // hysteresis is <= 120 x 6.3e-5 = 0.8 %.
  double hysteresis_z_threshold = 4.0;
  // A temperature model needs at least 2 plateaus whose temperatures span at
  // least this much [degC]; a narrower sweep would turn noise into slopes.
  // 5 degC: a 0.4 mg/degC offset drift moves 2 mg over it, several times
  // the per-plateau offset error of a 27-pose tumble.
  double min_span_c = 5.0;
  // With a single plateau or a span below min_span_c: false (default) is an
  // input error; true writes an order-0 model with method "constant" (the
  // plateau mean), which compensates at that temperature only and is
  // labelled so in model.json, the report and the exports.
  bool allow_constant = false;
};

struct ThermalSummary {
  int plateaus_used = 0;
  std::vector<int> plateaus_skipped;
  // Indices (PlateauFit::plateau) of the plateaus the model is fitted to.
  std::vector<int> model_plateaus;
  // Chosen order and leave-one-plateau-out prediction RMS (parameter units)
  // per sensor and parameter.
  std::array<std::array<int, kNumParams>, 2> order{};
  std::array<std::array<double, kNumParams>, 2> loo_rms{};
  ModelBranch branch = ModelBranch::kPooled;
  // Plateaus per branch (after assigning the "first" plateau) and the
  // hysteresis outcome; hysteresis_params = -1 when it was not computed.
  int heating_plateaus = 0, cooling_plateaus = 0;
  int hysteresis_params = -1;
  // The sweep's lever arm (ThermalModel::lever_arm), when plateau fits
  // estimated one.
  std::optional<SweepLeverArm> lever_arm;
  // Plateau fits whose g-sensitivity ThermalModel::g_sensitivity regresses
  // (0: none estimated it).
  int g_sensitivity_plateaus = 0;
  // Per sensor: why it is not determined at any plateau (ThermalModel::
  // not_determined_reason), empty when modelled.
  std::array<std::string, 2> not_determined_reason;
  std::vector<std::string> warnings;
  std::string BriefReport() const;
  // BriefReport plus a table of orders and leave-one-out errors per
  // parameter, and the significant hysteresis differences.
  std::string FullReport() const;
};

// The sweep's lever arm from the accelerometer fits of `plateaus` that
// estimated one (none: nullopt): their inverse-covariance weighted mean.
std::optional<SweepLeverArm> CombineLeverArms(const std::vector<const PlateauFit*>& plateaus);

// Weighted polynomial fit of one parameter: values y at temperatures
// (t - t_ref) with standard deviations sd. Order fixed.
ParamPolynomial FitPolynomial(const std::vector<double>& dt, const std::vector<double>& y,
                              const std::vector<double>& sd, int order, bool inflate_by_chi2);

// Leave-one-out prediction RMS of a fixed-order weighted fit (unweighted RMS
// of the prediction errors at the left-out points, in the parameter's units);
// `weighted` receives the weighted sum of squared normalised errors.
double LeaveOneOutRms(const std::vector<double>& dt, const std::vector<double>& y,
                      const std::vector<double>& sd, int order, double* weighted);

// A sensor whose fits are not_determined at every plateau is marked so in
// the model (ThermalModel::not_determined_reason) and the other sensor is
// modelled from the plateaus where it converged; throws kNumerical when no
// sensor is determined.
ThermalModel FitThermalModel(const ThermalOptions& options, const FitArtifact& fit,
                             ThermalSummary* summary);

// The branch of every plateau of `fit` (kHeating, kCooling or none), in the
// order of fit.plateaus, after assigning the "first" plateau as
// `first_joins_next_branch` says.
std::vector<std::optional<ModelBranch>> PlateauBranches(const FitArtifact& fit,
                                                        bool first_joins_next_branch);

}  // namespace chambercal
