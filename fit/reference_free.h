// Reference-free calibration of one plateau (Tedaldi, Pretto, Menegatti,
// "A robust and easy to implement method for IMU calibration without
// external equipments", ICRA 2014; the imu_tk case): no pose is known, only
// that the unit rests between motions.
//
// Accelerometer: at every static interval k the calibrated accelerometer
// a_k = T inv(K) (y_k - b) must have the norm of local gravity g. The
// maximum-likelihood form used here weights each norm residual by its
// standard deviation,
//
//   min_theta  sum_k  ((|a_k| - g) / sigma_k)^2,
//   sigma_k^2 = u_k^T (T inv(K)) Cov(y_k) (T inv(K))^T u_k,  u_k = a_k / |a_k|,
//
// which to first order is the maximum-likelihood estimate with the unknown
// gravity direction of every pose as a nuisance parameter (the direction's
// two tangent components absorb the noise orthogonal to u_k exactly). The
// norm cannot see a rotation of the platform frame: the three rotation
// angles are fixed by the gauge
//
//   alpha_xy = alpha_xz = alpha_yx = 0,
//
// i.e. with the columns of T (eq. 1) being the sensor axes in the platform
// frame, the accelerometer's x axis is platform x and its y axis lies in the
// platform x-y plane (T upper triangular, k > 0). 9 parameters remain:
// k_x k_y k_z b_x b_y b_z alpha_yz alpha_zx alpha_zy. The start point is the
// closed-form algebraic ellipsoid fit (a quadric through the pose means; its
// Cholesky factor is T inv(K) in exactly this gauge), refined by Ipopt.
//
// Gyroscope: all 12 parameters, expressed in the accelerometer's frame (the
// platform frame of the gauge). The calibrated rate T inv(K) (y - b) is
// integrated over each motion between consecutive static intervals (exact
// rotation per sample interval of the trapezoidal rate, right-Jacobian
// forward-mode derivative); the gravity direction the calibrated
// accelerometer saw at the first pose, rotated by the integrated motion, must
// match the one seen at the next pose. Residuals: the mismatch's two tangent
// components per motion, whitened by their covariance (gyro noise integrated
// over the motion plus the two poses' accelerometer direction noise), and the
// gyroscope's static means (which see b, the Earth's rate being below the
// noise), whitened by their covariance: the bias comes from the static
// intervals.
//
// Covariance: accelerometer, inverse Fisher information of its weighted norm
// residuals; gyroscope, the first-order (delta-method) covariance of the
// two-stage estimate, which also carries the accelerometer's direction noise
// and parameter uncertainty. Cramer-Rao bounds: see ReferenceFreeCramerRao.
//
// Joint refinement (ReferenceFreeOptions::joint, on by default): the
// sequential estimate starts one least-squares problem over both sensors'
// 21 parameters and the gravity direction of each static, so that the
// motions also inform the accelerometer and the accelerometer's direction
// noise is weighed where it arises; covariance, the inverse Gauss-Newton
// information with the directions eliminated (Schur complement).
#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/sensor_model.h"
#include "fit/least_squares.h"
#include "fit/rotation.h"
#include "fit/static_fit.h"

namespace chambercal {

// Parameters held at zero by the accelerometer gauge.
inline constexpr std::array<int, 3> kAccelGaugeFixed = {kAlphaXY, kAlphaXZ, kAlphaYX};
// The 9 parameters the accelerometer's gravity norm determines.
const std::vector<int>& AccelGaugeFree();
// The gauge in words (written to fit.json).
const char* AccelGaugeText();
const char* GyroGaugeText();

// One static interval: both sensors' sample statistics.
struct StaticObservation {
  int id = -1;  // pose id in residuals: the plan id when matched, else the interval's index
  bool train = true;
  long long n_samples = 0;
  std::array<Eigen::Vector3d, 2> mean{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::array<Eigen::Matrix3d, 2> sample_cov{Eigen::Matrix3d::Zero(), Eigen::Matrix3d::Zero()};
};

// The gyroscope samples of the motion from statics[from] to statics[to].
struct MotionObservation {
  int from = -1, to = -1;
  bool train = true;
  RateIntervals intervals;
};

struct ReferenceFreeData {
  std::vector<StaticObservation> statics;
  std::vector<MotionObservation> motions;
  double gravity_mps2 = 0;  // local gravity [m/s^2]
  // Per sensor: lower limit on each noise variance [output units^2], the
  // quantisation of the values (one count by default). The reference-free
  // fit takes it from here, not from StaticFitOptions::variance_floor.
  std::array<double, 2> variance_floor{1.0 / 12, 1.0 / 12};
};

// Options of the reference-free mode beyond the StaticFitOptions (noise
// weighting, variance floor, bounds, observability threshold, robust loss and
// Ipopt options) it shares with the known-orientation fit; the sensitivity
// bound applies to both sensors when a nominal is given.
struct ReferenceFreeOptions {
  // Passes that re-evaluate the noise weights (sigma_k, the motions'
  // covariances) at the current estimate; they depend on the parameters.
  // With a robust loss the IRLS passes do this too.
  int reweight_passes = 2;
  // Per sensor (accelerometer, gyroscope), when > 0 and a nominal is given:
  // |b_i - nominal b_i| <= bias_bound_si * |nominal k_i| (a bound on the
  // zero-input offset in m/s^2 or rad/s). 0 leaves b unbounded.
  std::array<double, 2> bias_bound_si{0, 0};
  // Without a nominal gyroscope: start from the isotropic scale s (M = s I)
  // minimising the motion residuals over a log-spaced grid of
  // scale_search_points values in [scale_search_min, scale_search_max]
  // [output units per rad/s].
  double scale_search_min = 1e-3;
  double scale_search_max = 1e7;
  int scale_search_points = 121;
  // Fewest training static intervals (the 9 parameters need 9) and motions.
  int min_static_poses = 9;
  int min_motions = 5;
  // Refuse the gyroscope fit when the training motions hardly turn about
  // some axis: the RMS rotation about the weakest axis below this fraction of
  // that about the strongest (the scale along that axis and the
  // misalignments involving it are then determined by little more than the
  // misalignment cross-talk). Hand-held and fixture sequences reach 0.3-1.
  double min_rotation_axis_ratio = 0.05;
  // Refuse the accelerometer fit when the training static poses' means lie
  // within this many standard deviations of their noise of one plane (the
  // up vectors are then in one plane and the scale along its normal is not
  // determined).
  double min_out_of_plane_sigma = 3.0;
  // After the sequential fit (accelerometer from the gravity norms, then the
  // gyroscope against the accelerometer's directions), refine both sensors
  // in one least-squares problem: the 9 free accelerometer and 12 gyroscope
  // parameters and the gravity direction of every static that trains or ends
  // a training motion (2 tangent parameters each). Residuals: each such
  // static's calibrated accelerometer mean against g u_k (norm and
  // direction; a test static contributes its direction only), the
  // gyroscope's training static means (bias), and each training motion's
  // mismatch between the start direction rotated by the integrated rates and
  // the end direction (gyroscope noise only), all whitened; the sequential
  // stages' robust weights are kept, reweight_passes passes re-centre the
  // directions and the whitening. The motions then also inform the
  // accelerometer's shape. Covariance: inverse Gauss-Newton information with
  // the directions eliminated (Schur complement); bound
  // ReferenceFreeBound::*_joint_split. Both sensors report the joint solver;
  // SensorFit::cost is the sum of the sensor's whitened squared residuals in
  // the joint problem (accelerometer rows, gyroscope and motion rows).
  // Monte-Carlo (fit_montecarlo, 27-pose plan, even/odd split, 400 trials):
  // at that bound within 6 % for all 21 parameters (the sequential estimate:
  // accelerometer 1.3-4.9x, gyroscope 1.0-2.5x above it), reported standard
  // deviation within 6 % of the spread; about 25 % more fit time.
  bool joint = true;
};

// Cramer-Rao bounds of the reference-free problem at given parameters, for
// the training statics and motions: Fisher information of the linearised
// measurement model with a nuisance gravity direction (2 tangent angles) per
// static interval, removed by the Schur complement.
struct ReferenceFreeBound {
  // Accelerometer data only (the accelerometer estimator's bound), 9 free
  // parameters embedded (gauge rows zero).
  ParamMatrix accel = ParamMatrix::Zero();
  // Accelerometer and gyroscope data jointly, the accelerometer parameters
  // also eliminated: the bound of the gyroscope's 12 parameters.
  ParamMatrix gyro = ParamMatrix::Zero();
  // The accelerometer block of the joint bound (<= accel: the motions also
  // carry information on the accelerometer's shape).
  ParamMatrix accel_joint = ParamMatrix::Zero();
  // The joint bounds (accelerometer block, gyroscope) when the statics held
  // out for testing enter only through their gravity direction, their
  // accelerometer norm staying held out: the bound of the joint refinement
  // (ReferenceFreeOptions::joint). Equal to accel_joint and gyro when every
  // static trains (or no test static ends a training motion).
  ParamMatrix accel_joint_split = ParamMatrix::Zero();
  ParamMatrix gyro_joint_split = ParamMatrix::Zero();
};

// `up` holds the gravity direction (unit, opposite to gravity, platform frame
// of the gauge) at each static; `sample_cov` the per-sample noise of each
// sensor [output units^2].
ReferenceFreeBound ReferenceFreeCramerRao(const SensorParams& accel, const SensorParams& gyro,
                                          const ReferenceFreeData& data,
                                          const std::vector<Eigen::Vector3d>& up,
                                          const std::array<Eigen::Matrix3d, 2>& sample_cov);

struct ReferenceFreeResult {
  std::array<SensorFit, 2> fit;  // index by Sensor
  std::array<SolverSummary, 2> solver;
  // Calibrated gravity direction at each static (platform frame of the gauge).
  std::vector<Eigen::Vector3d> up;
  ReferenceFreeBound bound;  // at the estimate, with the CRB noise
  std::string start;         // how the start point was found, per sensor
};

// Fits both sensors of one plateau. `nominal` (from the profile) bounds the
// sensitivities, starts the gyroscope and defines "before calibration";
// `crb_sample_cov` is the per-sample noise for the bounds (default: pooled
// over the statics). Throws Error(kNumerical) when the statics or motions
// cannot determine the parameters, naming them and what to add.
ReferenceFreeResult FitReferenceFree(
    const StaticFitOptions& estimator, const ReferenceFreeOptions& options,
    const ReferenceFreeData& data, const std::array<std::optional<SensorParams>, 2>& nominal,
    const std::array<std::optional<Eigen::Matrix3d>, 2>& crb_sample_cov);

// The rotation gauge_from_platform that takes platform coordinates to the
// accelerometer's gauge frame (x along the sensor's x axis, y in the plane of
// its x and y axes): the orthogonal factor of inv(M) = Q U, U upper
// triangular with positive diagonal, R = Q^T.
Eigen::Matrix3d AccelGaugeFromPlatform(const SensorParams& accel);

// The same sensor with its input expressed in a rotated frame,
// s_new = new_from_platform * s_platform: M' = M new_from_platform^T, b' = b,
// decomposed exactly into the 12 parameters (SensorParams::FromAffine).
SensorParams InFrame(const SensorParams& params, const Eigen::Matrix3d& new_from_platform);

}  // namespace chambercal
