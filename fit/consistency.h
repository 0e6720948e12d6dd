// The consistency gate: is a fit's chi-square what its noise allows?
//
// A least-squares fit "converges" whatever the data; when the model is wrong
// (a lever arm, g-sensitivity, clipping, a mislabelled pose) it converges to
// the wrong answer with a chi-square far above its degrees of freedom. With a
// correct model and honest noise, chi2 = sum_i ||W_i (y_i - f_i(theta))||^2
// over the training poses is chi-square distributed with dof = 3 n - 12 (15
// with a lever arm, 21 with the gyro's g-sensitivity), so its upper-tail
// probability p = Q(dof/2, chi2/2) is uniform on [0, 1] and the gate
// "p < p_threshold" trips on a correct fit with probability p_threshold
// (1e-6 by default) per sensor and plateau.
//
// The gate is applied in known-orientation mode only, where the pose means'
// covariance is measured (pooled sample covariance over thousands of
// samples) and the model is affine in (K inv(T), b), so chi2 is honest. The
// reference-free gyroscope's chi2 is not (rate-table spins are taken for
// static intervals), so no gate runs there.
//
// A fit that trips the gate gets status "inconsistent" (converged stays
// true: the solver did its job) and lists the poses whose studentized
// leave-one-out residual is largest (PoseDiscrepancy below).
#pragma once

#include <vector>

#include "core/artifacts.h"
#include "core/statistics.h"  // ChiSquareUpperTail
#include "fit/static_fit.h"

namespace chambercal {

struct ConsistencyOptions {
  // Run the gate (known-orientation fits).
  bool enabled = true;
  // A fit is inconsistent when Q(dof/2, chi2/2) < p_threshold: the false-
  // alarm probability of one sensor fit of one plateau with a correct model.
  double p_threshold = 1e-6;
  // How many poses SensorFit::worst_poses lists (largest t2 first).
  int worst_poses = 3;
};

// Studentized leave-one-out statistic of every pose of a known-orientation
// fit (train and test). With whitened residual e_i = W_i (y_i - f_i(theta)),
// whitened Jacobian A_i = W_i df_i/dtheta and Cov = (sum_train A^T A)^-1:
//   train pose: t2_i = e_i^T (I - H_ii)^-1 e_i,  H_ii = A_i Cov A_i^T,
//   test pose:  t2_i = e_i^T (I + H_ii)^-1 e_i,
// both the prediction error of pose i from a fit without it, whitened by that
// error's covariance (the block leave-one-out identity; exact for the affine
// model, which (K, alpha, b) reparametrises one to one). Under a correct
// model t2_i ~ chi-square(3). W_i is FitStaticSensor's whitener with
// `options` (pooled or per-pose covariance of the mean, variance floor), with
// unit weights (no robust loss); `params` is the fit's estimate; with
// `with_lever_arm` (`with_g_sensitivity`) theta includes the lever arm (K_g,
// PoseJacobian) and `poses` are the poses as fitted (StaticFitResult::poses).
std::vector<PoseDiscrepancy> PoseDiscrepancies(const StaticFitOptions& options,
                                               const std::vector<PoseObservation>& poses,
                                               const ParamVector& params,
                                               bool with_lever_arm = false,
                                               bool with_g_sensitivity = false);

// Runs the gate on one known-orientation sensor fit: sets fit->chi2 (the
// training poses' chi-square with unit weights: fit->cost without the robust
// loss's down-weighting), fit->p_value (with dof = fit->dof),
// fit->worst_poses, and status kStatusInconsistent when p < p_threshold.
// `poses`: as fitted (StaticFitResult::poses). A fit that did not
// converge, or has dof < 1, is left alone.
void CheckConsistency(const ConsistencyOptions& options, const StaticFitOptions& estimator,
                      const std::vector<PoseObservation>& poses, SensorFit* fit);

}  // namespace chambercal
