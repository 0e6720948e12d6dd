// Joint refinement of the temperature model over the pose data of all
// plateaus at once.
//
// The two-stage model (thermal_fit.h) fits every plateau alone and then
// regresses the parameters on the plateau's mean temperature. The joint model
// estimates the polynomial coefficients directly from the pose means: with
// theta_j(dT) = sum_k c_jk dT^k evaluated at each POSE's own temperature
// (dT = temp_c_pose - t_ref_c, so drift within a plateau is modelled and a
// plateau with few poses borrows strength from its neighbours), it solves,
// per sensor,
//
//   min_c  sum_poses || W_i (y_i - K(dT_i) inv(T(dT_i)) s_i - b(dT_i)) ||^2     (eq. 3, 6)
//
// (the gyroscope's prediction adds K_g(dT_i) f_i, below), with
// W_i^T W_i = inv(Cov(y_i)) (the pose mean's covariance: sample covariance
// / n, as the fit stage weights it), started from the two-stage
// coefficients, by Ipopt (fit/least_squares.h: exact sparse Jacobian,
// Gauss-Newton sparse Hessian). The polynomial orders are chosen on this
// joint problem (JointOptions::selection; by default empirical-Bayes
// shrinkage of the largest model's non-constant coefficients, one prior
// scale per family and power chosen by marginal likelihood; or joint AIC
// with Akaike-weighted averaging, or score-test growth).
//
// The gyroscope's g-sensitivity K_g (when the model has one) enters the
// gyro prediction additively, y_i = K inv(T) omega_i + b + K_g(dT_i) f_i
// (f_i the pose's specific force), and is refined with the rest in
// known-orientation mode: its entries' polynomial coefficients are unknowns
// like b's, at the two-stage regression's orders (no order selection, no
// shrinkage; they enter every model the joint AIC compares), and model.json's
// g_sensitivity carries the refined coefficients and their covariance. Each
// pose at its own temperature separates a bias drifting through a tumble
// from K_g, which the plateau fits (one temperature per plateau) cannot.
// Reference-free, K_g is the start's and not applied to the static poses.
//
// Reference-free mode (no known orientation): the accelerometer's true input
// of pose i is g * u_i with u_i an unknown unit vector, carried as 2 nuisance
// parameters per pose in a local tangent-plane parametrisation
//
//   u_i(d) = (u0_i + E_i d) / |u0_i + E_i d|,   E_i = orthonormal basis of u0_i's tangent plane,
//
// u0_i the start model's calibrated, normalised pose mean. A common rotation
// of all u_i (at each temperature) is then unobservable; it is fixed by
// holding three misalignment angles at 0 for all temperatures (the gauge,
// JointOptions::gauge; by default T upper triangular: the platform frame's x
// axis is the accelerometer's x axis and its xy plane contains the y axis,
// imu_tk's convention, and the fit stage's reference-free gauge). The
// gyroscope's platform frame is then that gauge frame, in which no rate is
// known: its static poses (zero rate in any frame) refine the bias
// polynomials, and its scale and misalignment polynomials stay the start's
// (the reference-free fit integrates the motions between poses for them).
//
// The problem is block-sparse (each pose's attitude couples only to its own
// three residuals and the coefficients). The covariance of the coefficients is
// the coefficient block of the inverse Gauss-Newton information J^T J,
// computed with CHOLMOD on the sparse normal equations (a supernodal
// Cholesky factor, solved for the coefficient columns only: the Schur
// complement of the nuisance block without forming any dense inverse).
#pragma once

#include <Eigen/SparseCore>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "fit/least_squares.h"
#include "fit/static_fit.h"
#include "thermal/shrinkage.h"

namespace chambercal {

struct JointOptions {
  using Mode = JointMode;
  Mode mode = Mode::kKnownOrientation;
  // Poses that enter: kTraining takes, per plateau, the poses the fit
  // trained on (fit.json's residuals; the test poses stay out of sample and
  // the two-stage and joint models see the same data); kAll takes every pose.
  // Without a fit artifact every pose is used.
  enum class PoseSelection { kTraining, kAll };
  PoseSelection poses = PoseSelection::kTraining;
  // Plateau indices (Plateau::index) to use; empty: every plateau.
  std::vector<int> plateaus;
  // Local gravity [m/s^2]; 0 takes plateaus.json's gravity_mps2.
  double gravity_mps2 = 0;
  // Covariance of a pose mean: the sample covariance pooled over the
  // plateau's poses (kPooled, the fit stage's default) or the pose's own
  // (kPerPose), divided by the pose's sample count.
  StaticFitOptions::Weighting weighting = StaticFitOptions::Weighting::kPooled;
  // Lower limit on each per-sample variance [output units^2]. Negative: one
  // count of quantisation (1/12) when the sensor's unit is "counts", 0 for SI
  // logs (whose variances may be far below 1/12).
  double variance_floor = -1;
  // Reference-free gauge: accelerometer parameters held at 0 (all their
  // coefficients). Three angles, one from each pair {alpha_yz, alpha_xz},
  // {alpha_zy, alpha_xy}, {alpha_zx, alpha_yx} that a small rotation moves
  // together. The default makes T upper triangular.
  std::vector<std::string> gauge = {"alpha_xy", "alpha_xz", "alpha_yx"};
  // Never let the band understate the error: scale the coefficient
  // covariance by the joint chi2/dof (dof: residuals - attitudes -
  // JointSensorSummary::effective_coefficients) when that exceeds 1 (the poses scatter
  // more than their covariances say), and add the start's between-plateau
  // excess per parameter (the part of the two-stage covariance its chi2/dof
  // inflation added: a polynomial of too low an order or hysteresis, an
  // absolute curve error the pose-level chi2 dilutes).
  bool inflate_by_chi2 = true;
  // Order selection on the joint problem (with grow_orders; a "constant"
  // start is never selected, its orders stay 0).
  enum class Selection {
    // Joint AIC (default): the polynomial orders minimise
    //   AIC(orders) = chi2(orders) + grow_threshold * (free coefficients)
    // over the pose residuals of the sensor, chi2(orders) being the joint
    // chi2 with every unknown re-fitted at those orders. It is evaluated on
    // the Gauss-Newton linearisation at the solution of the largest model
    // (every free parameter of order max_order): with that solution c, its
    // information H (coefficient block, attitudes profiled out) and
    // h = H c, a model keeping the coefficient set S has
    //   chi2(S) = chi2(full) + c^T H c - h_S^T inv(H_SS) h_S
    // (exact for a problem linear in the coefficients; the sensor model is
    // nearly linear in them). The search is stepwise from the start's
    // (two-stage) orders: each step moves the one parameter, to any order
    // 0..max_order (several powers at once, up or down), that lowers AIC the
    // most, until no move lowers it; the model is then re-solved (Ipopt) at
    // the selected orders (or averaged: average_models). Unlike the
    // per-parameter two-stage criteria this weighs every coefficient by what
    // it does to the pose residuals, with the correlations between
    // parameters, and its residual count (3 per pose) is far above the
    // coefficient count, so no small-sample penalty caps the orders on a
    // short sweep. Falls back to kScoreGrowth (with a
    // warning) when the largest model is not determined by the poses.
    kJointAic,
    // Growth only: after each solve every free parameter below max_order is
    // score-tested for one more power (the first-order chi2 drop with all
    // other unknowns re-fitted) and raised when the drop exceeds
    // grow_threshold, then re-solved, until no power qualifies. Never lowers
    // an order of the start.
    kScoreGrowth,
    // Empirical-Bayes shrinkage (default): no discrete order choice. The
    // largest model (every free parameter of order max_order) is solved, and
    // on its Gauss-Newton linearisation (solution c, information H with the
    // attitudes profiled out) every non-constant coefficient gets a Gaussian
    // prior towards 0, c_jk ~ N(0, tau_g^2), one scale tau_g per group of
    // comparable coefficients: the same power k (1..max_order) of the same
    // family (scale k_*, bias b_*, misalignment alpha_*), in span-scaled
    // units (the power's contribution at the largest |dT| of the sweep);
    // the constants are free. The scales are the empirical-Bayes (type-II
    // maximum likelihood) ones: they maximise the marginal likelihood of the
    // estimates of the penalised coefficients,
    //   c_G ~ N(0, V_GG + diag(tau^2)),   V = inv(H)
    // (the free coefficients integrated out under their flat prior), so a
    // group whose estimates scatter no more than their errors (the
    // quadratic and cubic misalignment drift of a unit with linear drift)
    // gets tau -> 0 and is removed, and one with a clear effect (a gyro
    // bias curvature) is hardly shrunk. The estimate is the posterior mean,
    // inv(H + L) H c with L = diag(1 / tau^2) (a ridge towards the constant
    // model with a data-chosen penalty per group), its covariance the
    // posterior inv(H + L), and the chi2/dof inflation counts the effective
    // coefficients tr(inv(H + L) H). Unlike a per-coefficient keep/drop
    // decision, the shrinkage pools a group's coefficients (James-Stein: the
    // total squared error of 3 or more coefficients is below that of the
    // unbiased estimate) and never jumps at a threshold; a misalignment slope
    // at 2-3 standard errors is shrunk a little instead of dropped or kept
    // whole. The coefficients are not re-solved; reference-free attitudes
    // are re-fitted to them. Falls back to kScoreGrowth (with a warning) when
    // the largest model is not determined by the poses.
    kEmpiricalBayes,
  };
  Selection selection = Selection::kEmpiricalBayes;
  // kEmpiricalBayes: which coefficients get a prior. kAll: the powers >= 1 of
  // every family (k, b, alpha); kMisalignment: only those of the alpha_*,
  // the scale and bias polynomials are then the largest model's unshrunk.
  enum class ShrinkGroups { kAll, kMisalignment };
  ShrinkGroups shrink_groups = ShrinkGroups::kAll;
  // kJointAic: instead of the selected model alone, the Akaike-weighted
  // average (weights exp(-AIC/2), Burnham & Anderson 2002, ch. 4) of the
  // selected model and every model that differs from it in the orders of
  // up to average_radius parameters (each at any other order
  // 0..max_order), all on the linearisation above; the coefficient covariance is the unconditional
  // one, sum_m w_m (C_m + (c_m - c_avg)(c_m - c_avg)^T), so that the band
  // includes the order uncertainty. Averaging removes the jump of a
  // selected estimate at the selection threshold (a coefficient near the
  // edge of detectability is shrunk instead of kept or dropped whole). Every
  // free polynomial then has order max_order (higher powers with small,
  // weight-shrunk coefficients); the coefficients are not re-solved, the
  // reference-free attitudes are re-fitted to them.
  bool average_models = true;
  // The models averaged: the selected one and every model that differs
  // from it in the orders of up to this many parameters (1 or 2; with 12
  // free parameters of orders 0..3: 1 + 36 models, or 1 + 36 + 594).
  int average_radius = 2;
  // Orders: the start's (the two-stage selection) when false; selected (or,
  // kEmpiricalBayes, shrunk from the largest model) on the joint problem by
  // `selection` when true. A polynomial of too low an
  // order biases the joint estimate of the parameters correlated with it (a
  // linear k_x pulls b_x), which the per-parameter two-stage selection
  // cannot see; one of too high an order adds its noise to them.
  bool grow_orders = true;
  // The chi2 price [-] of one coefficient: kJointAic's penalty per free
  // coefficient, kScoreGrowth's threshold on the score statistic (not used
  // by kEmpiricalBayes). 2 is Akaike's (the two-stage default criterion).
  double grow_threshold = 2.0;
  // Highest polynomial order the joint selection considers, and the order of
  // kEmpiricalBayes's largest model (also limited to plateaus - 2).
  int max_order = 3;
  // The guard of the two-stage model (ThermalOptions::min_span_c), applied
  // to the plateaus the refinement uses: fewer than 2 of them, or a span of
  // their temperatures below this [degC], is an input error, so that a
  // narrow sweep never turns noise into slopes here either. A start labelled
  // "constant" (ThermalOptions::allow_constant) is refined as constants: its
  // orders stay 0 (no grow_orders), one plateau suffices, and the result
  // keeps method "constant". 5 degC: the two-stage default.
  double min_span_c = 5.0;
  // Ipopt settings. The start (two-stage) is close to the optimum.
  SolverOptions solver;
};

struct JointSensorSummary {
  int poses = 0;
  int residuals = 0;
  int coefficients = 0;  // free polynomial coefficients
  int nuisance = 0;      // attitude parameters
  int jacobian_nonzeros = 0;
  double initial_chi2 = 0, chi2 = 0;
  int iterations = 0;
  std::string status;
  int derivative_check_errors = 0;  // with solver.check_derivatives
  int order_increases = 0;          // parameters whose order ended above the start's
  int order_decreases = 0;          // parameters whose order ended below the start's
  int selection_steps = 0;          // kJointAic: accepted moves of the stepwise search
  int averaged_models = 0;          // kJointAic with average_models: models averaged
  double selected_weight = 0;       // ... and the Akaike weight of the selected one
  // kEmpiricalBayes: prior scale / RMS standard error of the group's
  // estimates, tau_g / sqrt(mean V_ii), per group 3 family + (power - 1)
  // (family 0 k, 1 b, 2 alpha); 0: the group's powers are removed; -1: no
  // such group (held, or not shrunk).
  std::array<double, 9> prior_to_error{-1, -1, -1, -1, -1, -1, -1, -1, -1};
  // Coefficients the chi2/dof inflation counts: `coefficients`, or with
  // model averaging the Akaike-weighted mean size of the models averaged.
  double effective_coefficients = 0;
  double solve_seconds = 0;       // Ipopt
  double covariance_seconds = 0;  // sparse normal equations + CHOLMOD
};

struct JointSummary {
  JointMode mode = JointMode::kKnownOrientation;
  int plateaus = 0;
  std::array<JointSensorSummary, 2> sensor;
  double seconds = 0;
  std::vector<std::string> warnings;
  std::string BriefReport() const;
};

// Refines `start` (the two-stage model of the same sweep) over the pose data
// of `plateaus`. `fit` (may be null) gives the training split. Throws
// chambercal::Error: kInput for inconsistent artifacts, kNumerical when the
// poses do not determine the coefficients or the solver fails.
ThermalModel RefineThermalModel(const JointOptions& options, const PlateausArtifact& plateaus,
                                const FitArtifact* fit, const ThermalModel& start,
                                JointSummary* summary);

// Block [0, num_coeffs) x [0, num_coeffs) of inv(J^T J) for a sparse
// Jacobian whose first num_coeffs columns are the coefficients and the rest
// nuisance parameters: the inverse of the Schur complement of the nuisance
// block, computed with CHOLMOD (supernodal Cholesky of the Jacobi-scaled
// sparse normal equations, solved for the coefficient columns only). Throws
// Error(kNumerical) when J^T J is singular.
Eigen::MatrixXd CoefficientCovarianceFromJacobian(const Eigen::SparseMatrix<double>& jacobian,
                                                  int num_coeffs);

}  // namespace chambercal
