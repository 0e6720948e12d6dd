// The nonlinearity check of a known-orientation fit.
//
// The paper's model is affine in the input: y = M s + b, M = K inv(T). A
// datasheet states how far a part departs from that (its nonlinearity). The
// check extends the model, per output axis a, by a second-order scale term
//
//   y_a = (M s + b)_a + c_a u_a^2,   u = M s   (output units),
//
// (the error a quadratic sensor adds grows with the square of its own scaled
// input; this is also the form the simulator's --*-quadratic-scale uses) and
// estimates c = (c_x, c_y, c_z) at the linear fit's solution theta: with
// whitened residuals e_i = W_i (y_i - f_i(theta)), A_i = W_i df_i/dtheta (12
// columns, 15 with an estimated lever arm, 21 with K_g: PoseJacobian) and B_i = W_i
// diag(u_i^2) over the training poses, the linearised augmented least
// squares gives
//
//   c = S^-1 (B^T e - B^T A (A^T A)^-1 A^T e),  Cov(c) = S^-1,
//   S = B^T B - B^T A (A^T A)^-1 A^T B   (Schur complement),
//
// i.e. one Gauss-Newton step of the augmented model from theta (exact to
// first order; the score test of c = 0). Unit weights (no robust loss), the
// whiteners of FitStaticSensor. The delivered model stays linear.
//
// Each axis is reported as a nonlinearity in % of the range R_a of u_a the
// training poses cover (AxisNonlinearity, core/artifacts.h): the deviation of
// c u^2 from its best straight line over R is |c| R^2 / 8, so 100 c R / 8 %.
// For a quadratic part this is at most the nonlinearity over any wider range
// (the datasheet's full scale), so a datasheet limit applies to it. Under a
// linear sensor z_a = c_a / sigma_a is N(0, 1); an axis is significant when its
// two-sided p is below p_threshold / 3, so a linear sensor's fit raises a
// false alarm with probability at most p_threshold.
#pragma once

#include <optional>
#include <vector>

#include "core/artifacts.h"
#include "fit/static_fit.h"

namespace chambercal {

struct NonlinearityOptions {
  // False-alarm probability per sensor fit (Bonferroni over its 3 axes).
  double p_threshold = 1e-6;
  // Smallest eigenvalue of the Schur complement S scaled to unit diagonal
  // (relative to B^T B's) below which c is not determined by the poses (e.g.
  // an axis whose input takes only two values).
  double observability_threshold = 1e-9;
};

// The check on one converged known-orientation sensor fit; `poses` as fitted
// (StaticFitResult::poses), `estimator` the options the fit used (whiteners).
// Empty when the fit did not converge or the training poses do not
// determine c.
std::optional<NonlinearityFit> CheckNonlinearity(const NonlinearityOptions& options,
                                                 const StaticFitOptions& estimator,
                                                 const std::vector<PoseObservation>& poses,
                                                 const SensorFit& fit);

}  // namespace chambercal
