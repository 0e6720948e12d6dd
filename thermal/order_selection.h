// Polynomial order selection of the temperature models: the per-parameter
// criteria of the two-stage model (thermal_fit.h, ThermalOptions::Criterion)
// and the joint AIC of the joint refinement (joint_fit.h,
// JointOptions::Selection::kJointAic), with its Akaike-weighted model average.
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "core/sensor_model.h"
#include "thermal/thermal_fit.h"

namespace chambercal::thermal_internal {

// The order 0..max_order of one parameter's weighted polynomial fit over the
// plateaus (values y at temperatures dt with standard deviations sd) that
// minimises `criterion`.
int SelectTwoStageOrder(ThermalOptions::Criterion criterion, const std::vector<double>& dt,
                        const std::vector<double>& y, const std::vector<double>& sd, int max_order);

// The joint-AIC order selection on the linearisation at the largest model:
// coefficients c (its solution, columns col[j] .. col[j] + full_n[j] - 1 of
// parameter j, -1 for held parameters) with information h (coefficient
// block, nuisance profiled out). A model keeping the coefficient set S has
// chi2(S) - chi2(full) = c^T h c - g_S^T inv(h_SS) g_S with g = h c, and
// linear solution inv(h_SS) g_S.
struct JointSelection {
  std::array<int, kNumParams> n{};  // selected coefficient counts
  int steps = 0;                    // accepted moves of the stepwise search
  // The estimate in the full layout (0 for dropped powers) and its
  // covariance: the selected model's, or with averaging the Akaike-weighted
  // average over the selected model and its neighbours and the unconditional
  // covariance sum_m w_m (C_m + (c_m - c_avg)(c_m - c_avg)^T).
  Eigen::VectorXd c;
  Eigen::MatrixXd cov;
  int models = 1;              // models averaged
  double selected_weight = 1;  // Akaike weight of the selected model
  double effective = 0;        // coefficients: |S|, or sum_m w_m |S_m| with averaging
};

// Starting from `n` (coefficients per parameter), each step moves the one
// parameter, to any count 1..full_n[j], that lowers chi2(S) + price |S| the
// most, until no move lowers it. With `average`, the estimate is averaged
// over the selected model and every model that differs from it in the
// counts of up to `radius` (1 or 2) parameters, with Akaike weights
// exp(-AIC/2). The columns from `always_from` on (-1: none; the joint
// refinement's K_g coefficients) are in every model.
JointSelection SelectJointOrders(const Eigen::MatrixXd& h, const Eigen::VectorXd& c,
                                 const std::array<int, kNumParams>& col,
                                 const std::array<int, kNumParams>& full_n,
                                 std::array<int, kNumParams> n, double price, bool average,
                                 int radius, int always_from = -1);

}  // namespace chambercal::thermal_internal
