// Rotation helpers for the reference-free gyroscope fit: SO(3) exponential
// and its right Jacobian, the inverse sensor model with its Jacobian, and the
// integration of calibrated gyroscope samples into a rotation with the exact
// first derivative of the discretised integral.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/sensor_model.h"

namespace chambercal {

// [v]_x, the cross-product matrix: Skew(a) * b = a x b.
Eigen::Matrix3d Skew(const Eigen::Vector3d& v);

// exp([phi]_x) (Rodrigues), phi = axis * angle [rad].
Eigen::Matrix3d ExpSO3(const Eigen::Vector3d& phi);

// log of a rotation matrix: axis * angle with angle in [0, pi].
Eigen::Vector3d LogSO3(const Eigen::Matrix3d& R);

// Right Jacobian of SO(3): Exp(phi + d) = Exp(phi) Exp(J_r(phi) d) + O(|d|^2).
Eigen::Matrix3d RightJacobianSO3(const Eigen::Vector3d& phi);

// Calibrated input of the inverse model, T inv(K) (y - b) (the quantity of
// eq. 6), with d/d(theta) (3x12) and d/dy (3x3) when the pointers are non-null.
Eigen::Vector3d CorrectWithJacobian(const SensorParams& params, const Eigen::Vector3d& y,
                                    ParamJacobian* J_theta = nullptr,
                                    Eigen::Matrix3d* J_y = nullptr);

// Raw gyroscope samples of one motion, prepared for integration: interval j
// spans [t_j, t_j+1] and uses the trapezoidal raw rate (y_j + y_j+1) / 2.
struct RateIntervals {
  std::vector<double> dt_s;            // t_j+1 - t_j [s], > 0
  std::vector<Eigen::Vector3d> y_mid;  // (y_j + y_j+1) / 2, output units
  double duration_s = 0;
};

// Builds the intervals from n >= 2 samples (t in seconds, increasing).
RateIntervals MakeRateIntervals(const std::vector<double>& t_s,
                                const std::vector<Eigen::Vector3d>& y);

struct IntegratedRotation {
  // Rotation of the sensor frame over the motion: the frame at the end
  // expressed in the frame at the start, R = prod_j Exp(omega_j dt_j) with
  // omega_j = T inv(K) (y_mid_j - b) (body rates in the calibrated frame).
  // A vector fixed in the world, seen as v0 at the start, is R^T v0 at the end.
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  // Right perturbation per parameter: R(theta + d) = R Exp(J_phi_theta d),
  // exact for the discretised product (3x12).
  ParamJacobian J_phi_theta = ParamJacobian::Zero();
  // Covariance of the right perturbation caused by white output noise with
  // per-sample covariance `sample_cov` (output units^2) [rad^2]; each sample
  // weighs dt in the integral (first order).
  Eigen::Matrix3d noise_cov = Eigen::Matrix3d::Zero();
};

// Integrates calibrated rates over `intervals`. J_phi_theta is filled when
// `with_jacobian`; noise_cov when `sample_cov` is non-null.
IntegratedRotation IntegrateRotation(const SensorParams& params, const RateIntervals& intervals,
                                     bool with_jacobian,
                                     const Eigen::Matrix3d* sample_cov = nullptr);

}  // namespace chambercal
