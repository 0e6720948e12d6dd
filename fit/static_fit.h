// Per-plateau estimation of the 12 parameters of one sensor from poses with
// known input (paper eq. 6, known-orientation mode).
//
// Each pose i contributes the sample mean y_i of the sensor output and the
// known true input s_i (gravity * up for the accelerometer, rate-table rate for
// the gyroscope). The estimate maximises the likelihood under Gaussian noise:
//
//   min_theta  sum_i || L_i^{-1} (y_i - K inv(T) s_i - b) ||^2 ,   L_i L_i^T = Cov(y_i)
//
// i.e. eq. 6 with the residual taken where the noise enters (the sensor's
// output) and weighted by the covariance of each pose mean; for equal,
// isotropic noise and K near identity it reduces to the paper's eq. 6. The
// model is affine in (M = K inv(T), b), so a closed-form weighted linear
// solve gives the start point (no hand-tuned seed); Ipopt then refines under
// the bounds. Covariance: inverse Fisher information at the solution.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/sensor_model.h"
#include "fit/least_squares.h"
#include "fit/robust_loss.h"

namespace chambercal {

// One pose's data for one sensor.
struct PoseObservation {
  int pose = -1;
  Eigen::Vector3d s_true_si = Eigen::Vector3d::Zero();   // platform frame, m/s^2 or rad/s
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();        // output units
  Eigen::Matrix3d sample_cov = Eigen::Matrix3d::Zero();  // of single samples, output units^2
  long long n_samples = 0;
  bool train = true;
  // Accelerometer on a rate table: d(specific force)/d(r) = [w]x^2 (w the
  // pose's rate [rad/s], platform frame), so that a sensor at r [m] from the
  // table's axis sees g up + [w]x^2 r (LeverArmJacobian). Zero for static
  // poses and for the gyroscope.
  Eigen::Matrix3d lever = Eigen::Matrix3d::Zero();
  bool Spinning() const { return !lever.isZero(0.0); }
  // Gyroscope: the specific force at the pose [m/s^2], platform frame, that
  // its g-sensitivity K_g responds to (fit/g_sensitivity.h). Zero for the
  // accelerometer.
  Eigen::Vector3d force_si = Eigen::Vector3d::Zero();
};

// [w]x^2 = w w^T - |w|^2 I: the centripetal specific force w x (w x r) of a
// point at r on a platform turning at w [rad/s] is [w]x^2 r.
Eigen::Matrix3d LeverArmJacobian(const Eigen::Vector3d& w_radps);

struct StaticFitOptions {
  // How the covariance of each pose mean is formed: kPooled uses the
  // sample covariance pooled over all poses of the plateau (the sensor's
  // white noise does not depend on the pose; most stable), kPerPose the pose's
  // own sample covariance (for rigs whose motion adds pose-dependent noise).
  // Either is divided by the pose's sample count.
  enum class Weighting { kPooled, kPerPose };
  Weighting weighting = Weighting::kPooled;
  // Lower limit on each noise variance [output units^2]: one count of
  // quantisation (1/12) by default, so constant (fully quantised) axes do not
  // get infinite weight. Set 0 for SI logs with exact values.
  double variance_floor = 1.0 / 12.0;
  // Bounds: each k_i within +-fraction of the nominal k_i (when a nominal is
  // given), each alpha within +-max_alpha_rad.
  double sensitivity_bound_fraction = 0.25;
  double max_alpha_rad = 0.1;
  // When > 0 and a nominal is given: each |b_i - nominal b_i| <= bias_bound_si
  // * |nominal k_i|, i.e. a bound on the zero-input offset in SI units
  // (m/s^2 or rad/s). 0 leaves b unbounded.
  double bias_bound_si = 0;
  // Relative eigenvalue threshold of the scaled Fisher information below which
  // a parameter combination is declared unobservable.
  double observability_threshold = 1e-9;
  // Optional robust loss over pose residuals (IRLS); also sets the outlier
  // threshold used to flag poses in fit.json.
  RobustLossOptions robust;
  SolverOptions solver;
  // What to do with the centripetal specific force of spinning accelerometer
  // poses (PoseObservation::lever): kEstimate fits the lever arm r (3 more
  // parameters, platform frame, with unit robust weights) and refuses pose
  // sets whose spins do not determine it (spins about at least two
  // non-parallel axes); kExclude leaves the spinning poses out; kIgnore
  // takes r = 0 (the paper's model); kAuto (default) estimates when the
  // training spins determine r, else excludes.
  enum class LeverArm { kAuto, kEstimate, kExclude, kIgnore };
  LeverArm lever_arm = LeverArm::kAuto;
  // The gyroscope's g-sensitivity K_g (omega_meas = K inv(T) omega + K_g f
  // + b, PoseObservation::force_si): kAuto (default) estimates it (9 more
  // parameters, unit robust weights) when the static training poses
  // determine it (their up vectors not all in one plane), else takes K_g =
  // 0; kOff takes K_g = 0 (the paper's 12-parameter model).
  enum class GSensitivity { kAuto, kOff };
  GSensitivity g_sensitivity = GSensitivity::kAuto;
};

struct StaticFitResult {
  SensorFit fit;  // artifact view (params, covariance, residuals, status, lever arm)
  SolverSummary solver;
  double chi2 = 0;  // weighted residual sum over training poses
  int dof = 0;      // 3 * training poses - 12 (- 3 with a lever arm, - 9 with K_g)
  // The poses as fitted: without the excluded spinning poses, with the
  // estimated lever arm's specific force added to s_true_si and the
  // estimated K_g f taken off the means.
  std::vector<PoseObservation> poses;
};

// Jacobian of pose `o`'s predicted output at `params` with respect to the
// 12 parameters and, when `with_lever_arm`, the lever arm r (3 more
// columns, M o.lever), then, when `with_g_sensitivity`, K_g's row-major
// entries (9 more, GSensitivityJacobian(o.force_si)).
Eigen::Matrix<double, 3, Eigen::Dynamic> PoseJacobian(const SensorParams& params,
                                                      const PoseObservation& o, bool with_lever_arm,
                                                      bool with_g_sensitivity = false);
// PoseJacobian's number of columns.
int FittedParamCount(bool with_lever_arm, bool with_g_sensitivity);
// d(K_g f)/d(g_xx, g_xy, ..., g_zz): row a holds f^T in columns 3a..3a+2.
Eigen::Matrix<double, 3, kNumGSensitivity> GSensitivityJacobian(const Eigen::Vector3d& f_mps2);

// Fits one sensor. `nominal` (from the sensor profile) bounds k and gives the
// "before calibration" residuals; without it the bounds on k are off and the
// uncalibrated model is the isotropic scale of the estimate with zero bias.
// With a robust loss every IRLS pass repeats the weighted closed-form solve
// and the Ipopt refinement; the covariance is then the inverse of the
// weighted Fisher information (a down-weighted pose counts as one with its
// variance divided by its weight).
//
// Pose residuals are reported in SI units and in mg / deg/s; each pose's rho
// is its whitened residual (RMS over the 3 axes, in sigmas) with, for test
// poses, the prediction's uncertainty J Cov(theta) J^T added to the noise.
// `crb_sample_cov` (per-sample noise covariance from the sensor profile), if
// given, is used for the Cramer-Rao bound; otherwise the pooled estimate.
// Throws Error(kNumerical) when the training poses cannot determine all 12
// parameters, naming them and the poses to add.
StaticFitResult FitStaticSensor(const StaticFitOptions& options, Sensor sensor,
                                const std::vector<PoseObservation>& poses,
                                const std::optional<SensorParams>& nominal,
                                const std::optional<Eigen::Matrix3d>& crb_sample_cov);

// Inverse Fisher information of the 12 parameters at `params` for the given
// poses (training poses only) and per-sample noise covariance, i.e. the
// Cramer-Rao bound of any unbiased estimator on that pose set; with
// `with_lever_arm` (`with_g_sensitivity`), the 12 parameters' block of the
// bound with r (K_g) a nuisance parameter.
ParamMatrix CramerRaoBound(const SensorParams& params, const std::vector<PoseObservation>& poses,
                           const Eigen::Matrix3d& sample_cov, bool with_lever_arm = false,
                           bool with_g_sensitivity = false);

}  // namespace chambercal
