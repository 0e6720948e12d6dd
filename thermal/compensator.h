// Per-sample compensation with a thermal model: the class a C++ user links
// against and calls for every sample.
#pragma once

#include <Eigen/Core>

#include "core/artifacts.h"

namespace chambercal {

class Compensator {
 public:
  explicit Compensator(ThermalModel model);

  // Calibrated value in the platform frame, SI units (m/s^2 or rad/s), of a
  // raw output `raw` (the log's units) at sensor temperature temp_c.
  // Outside the model's validity range the temperature is clamped to it and
  // *clamped (if non-null) is set: the model is never extrapolated silently.
  // For the gyroscope this is the 12-parameter correction: with a model
  // that has a g-sensitivity use ApplyGyro.
  Eigen::Vector3d Apply(Sensor sensor, const Eigen::Vector3d& raw, double temp_c,
                        bool* clamped = nullptr) const;

  // The gyroscope's calibrated rate [rad/s, platform frame] with the model's
  // g-sensitivity: omega = T inv(K) (raw - b - K_g f), f the specific force
  // of the same sample, i.e. the compensated accelerometer output
  // Apply(kAccel, accel_raw, temp_c) [m/s^2, platform frame]. Equals
  // Apply(kGyro, raw, temp_c) when the model has no K_g. Clamps as Apply.
  Eigen::Vector3d ApplyGyro(const Eigen::Vector3d& raw, const Eigen::Vector3d& specific_force_si,
                            double temp_c, bool* clamped = nullptr) const;

  // Covariance [SI units^2] of Apply()'s result that the model's coefficient
  // uncertainty causes (the propagated confidence band; the raw sample's own
  // noise is not included): J C J^T with C the coefficient covariance
  // (ThermalModel::coeff_covariance, or its per-parameter blocks when the
  // model has none) and J = d(calibrated)/d(coefficients) =
  // -inv(K inv(T)) d(prediction)/d(theta) d(theta)/d(coefficients) (eq. 3).
  // K_g's uncertainty is not included.
  Eigen::Matrix3d ApplyCovariance(Sensor sensor, const Eigen::Vector3d& raw, double temp_c) const;

  const ThermalModel& model() const { return model_; }

 private:
  // Apply and ApplyCovariance throw kUsage for a sensor the model does not
  // determine (ThermalModel::Determined).
  void RequireDetermined(Sensor sensor) const;

  ThermalModel model_;
};

// d(calibrated output)/d(coefficients), 3 x NumCoeffs(sensor), at raw output
// `raw` and temperature temp_c (not clamped), in the order of
// ThermalModel::CoeffIndex.
Eigen::MatrixXd CalibratedJacobian(const ThermalModel& model, Sensor sensor,
                                   const Eigen::Vector3d& raw, double temp_c);

// The coefficient covariance of a sensor: coeff_covariance when present,
// otherwise block diagonal from the per-parameter covariances.
Eigen::MatrixXd CoefficientCovariance(const ThermalModel& model, Sensor sensor);

}  // namespace chambercal
