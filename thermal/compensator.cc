#include "thermal/compensator.h"

#include <Eigen/LU>
#include <algorithm>
#include <string>

#include "core/error.h"

namespace chambercal {

Compensator::Compensator(ThermalModel model) : model_(std::move(model)) {}

void Compensator::RequireDetermined(Sensor sensor) const {
  if (model_.Determined(sensor)) return;
  throw Error(ErrorKind::kUsage,
              std::string("the model's ") + SensorName(sensor) + " is not determined (" +
                  model_.not_determined_reason[static_cast<int>(sensor)] +
                  "): it has no calibration",
              "check ThermalModel::Determined before compensating the sensor");
}

Eigen::Vector3d Compensator::Apply(Sensor sensor, const Eigen::Vector3d& raw, double temp_c,
                                   bool* clamped) const {
  RequireDetermined(sensor);
  const double t = std::clamp(temp_c, model_.t_min_c, model_.t_max_c);
  if (clamped) *clamped = t != temp_c;
  return model_.Evaluate(sensor, t).Correct(raw);
}

Eigen::Vector3d Compensator::ApplyGyro(const Eigen::Vector3d& raw,
                                       const Eigen::Vector3d& specific_force_si, double temp_c,
                                       bool* clamped) const {
  const double t = std::clamp(temp_c, model_.t_min_c, model_.t_max_c);
  if (clamped) *clamped = t != temp_c;
  return model_.Evaluate(Sensor::kGyro, t)
      .Correct(raw - model_.GSensitivityAt(t) * specific_force_si);
}

Eigen::Matrix3d Compensator::ApplyCovariance(Sensor sensor, const Eigen::Vector3d& raw,
                                             double temp_c) const {
  RequireDetermined(sensor);
  const double t = std::clamp(temp_c, model_.t_min_c, model_.t_max_c);
  const Eigen::MatrixXd j = CalibratedJacobian(model_, sensor, raw, t);
  return j * CoefficientCovariance(model_, sensor) * j.transpose();
}

Eigen::MatrixXd CalibratedJacobian(const ThermalModel& model, Sensor sensor,
                                   const Eigen::Vector3d& raw, double temp_c) {
  const SensorParams p = model.Evaluate(sensor, temp_c);
  const Eigen::Vector3d c = p.Correct(raw);
  // Predict(Correct(raw)) = raw for every theta, so
  // J_true dc + J_theta dtheta = 0 and dc/dtheta = -inv(J_true) J_theta.
  ParamJacobian j_theta;
  Eigen::Matrix3d j_true;
  p.Predict(c, &j_theta, &j_true);
  const Eigen::Matrix<double, 3, kNumParams> dc = -j_true.inverse() * j_theta;
  const int si = static_cast<int>(sensor);
  const double dt = temp_c - model.t_ref_c;
  Eigen::MatrixXd out(3, model.NumCoeffs(sensor));
  for (int i = 0; i < kNumParams; ++i) {
    const int base = model.CoeffIndex(sensor, i, 0);
    double pw = 1;
    for (size_t k = 0; k < model.params[si][i].coeffs.size(); ++k, pw *= dt) {
      out.col(base + static_cast<int>(k)) = dc.col(i) * pw;
    }
  }
  return out;
}

Eigen::MatrixXd CoefficientCovariance(const ThermalModel& model, Sensor sensor) {
  const int si = static_cast<int>(sensor);
  const int n = model.NumCoeffs(sensor);
  if (model.coeff_covariance[si].rows() == n && model.coeff_covariance[si].cols() == n) {
    return model.coeff_covariance[si];
  }
  Eigen::MatrixXd c = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < kNumParams; ++i) {
    const ParamPolynomial& p = model.params[si][i];
    const int k = static_cast<int>(p.coeffs.size());
    if (p.covariance.rows() == k && p.covariance.cols() == k) {
      c.block(model.CoeffIndex(sensor, i, 0), model.CoeffIndex(sensor, i, 0), k, k) = p.covariance;
    }
  }
  return c;
}

}  // namespace chambercal
