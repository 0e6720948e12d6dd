#include "fit/rotation.h"

#include <Eigen/Geometry>
#include <cmath>

#include "core/error.h"

namespace chambercal {

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0, -v[2], v[1],  //
      v[2], 0, -v[0],   //
      -v[1], v[0], 0;
  return s;
}

namespace {

// Coefficients of Exp and J_r for angle^2 = theta2:
//   Exp(phi) = I + a S + b S^2,  J_r(phi) = I - b S + c S^2,  S = [phi]_x,
// a = sin(t)/t, b = (1 - cos t)/t^2, c = (t - sin t)/t^3; series below
// t = 1e-4 (truncation error < 1e-17).
void SO3Coefficients(double theta2, double* a, double* b, double* c) {
  if (theta2 < 1e-8) {
    *a = 1 - theta2 / 6;
    *b = 0.5 - theta2 / 24;
    *c = 1.0 / 6 - theta2 / 120;
    return;
  }
  const double theta = std::sqrt(theta2);
  const double s = std::sin(theta), co = std::cos(theta);
  *a = s / theta;
  *b = (1 - co) / theta2;
  *c = (theta - s) / (theta2 * theta);
}

// x I + y S + z phi phi^T (S^2 = phi phi^T - theta^2 I).
Eigen::Matrix3d Compose(const Eigen::Vector3d& phi, double x, double y, double z) {
  Eigen::Matrix3d m;
  m(0, 0) = x + z * phi[0] * phi[0];
  m(1, 1) = x + z * phi[1] * phi[1];
  m(2, 2) = x + z * phi[2] * phi[2];
  m(0, 1) = z * phi[0] * phi[1] - y * phi[2];
  m(1, 0) = z * phi[0] * phi[1] + y * phi[2];
  m(0, 2) = z * phi[0] * phi[2] + y * phi[1];
  m(2, 0) = z * phi[0] * phi[2] - y * phi[1];
  m(1, 2) = z * phi[1] * phi[2] - y * phi[0];
  m(2, 1) = z * phi[1] * phi[2] + y * phi[0];
  return m;
}

}  // namespace

Eigen::Matrix3d ExpSO3(const Eigen::Vector3d& phi) {
  const double theta2 = phi.squaredNorm();
  double a, b, c;
  SO3Coefficients(theta2, &a, &b, &c);
  return Compose(phi, 1 - b * theta2, a, b);
}

Eigen::Vector3d LogSO3(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Eigen::Matrix3d RightJacobianSO3(const Eigen::Vector3d& phi) {
  const double theta2 = phi.squaredNorm();
  double a, b, c;
  SO3Coefficients(theta2, &a, &b, &c);
  return Compose(phi, 1 - c * theta2, -b, c);
}

Eigen::Vector3d CorrectWithJacobian(const SensorParams& params, const Eigen::Vector3d& y,
                                    ParamJacobian* J_theta, Eigen::Matrix3d* J_y) {
  const Eigen::Matrix3d t = params.T();
  const Eigen::Vector3d z = (y - params.b).cwiseQuotient(params.k);  // K^-1 (y - b)
  if (J_theta != nullptr) {
    J_theta->setZero();
    for (int i = 0; i < 3; ++i) {
      J_theta->col(kKx + i) = -t.col(i) * (z[i] / params.k[i]);
      J_theta->col(kBx + i) = -t.col(i) / params.k[i];
    }
    // dT/d(alpha) of eq. 1 applied to z.
    J_theta->col(kAlphaXY)(2) = -z[0];
    J_theta->col(kAlphaXZ)(1) = z[0];
    J_theta->col(kAlphaYX)(2) = z[1];
    J_theta->col(kAlphaYZ)(0) = -z[1];
    J_theta->col(kAlphaZX)(1) = -z[2];
    J_theta->col(kAlphaZY)(0) = z[2];
  }
  if (J_y != nullptr) *J_y = t * params.k.cwiseInverse().asDiagonal();
  return t * z;
}

RateIntervals MakeRateIntervals(const std::vector<double>& t_s,
                                const std::vector<Eigen::Vector3d>& y) {
  if (t_s.size() != y.size() || t_s.size() < 2) {
    throw Error(ErrorKind::kInput, "a motion segment needs at least two gyroscope samples",
                "re-run ingest so that motion segments include their end samples");
  }
  RateIntervals out;
  out.dt_s.reserve(t_s.size() - 1);
  out.y_mid.reserve(t_s.size() - 1);
  for (size_t j = 0; j + 1 < t_s.size(); ++j) {
    const double dt = t_s[j + 1] - t_s[j];
    if (!(dt > 0)) {
      throw Error(ErrorKind::kInput,
                  "motion segment time stamps are not increasing at t = " + std::to_string(t_s[j]),
                  "check the log's time column");
    }
    out.dt_s.push_back(dt);
    out.y_mid.push_back(0.5 * (y[j] + y[j + 1]));
    out.duration_s += dt;
  }
  return out;
}

IntegratedRotation IntegrateRotation(const SensorParams& params, const RateIntervals& intervals,
                                     bool with_jacobian, const Eigen::Matrix3d* sample_cov) {
  IntegratedRotation out;
  Eigen::Matrix3d noise_in = Eigen::Matrix3d::Zero();
  if (sample_cov != nullptr) {
    const Eigen::Matrix3d j_y = params.T() * params.k.cwiseInverse().asDiagonal();
    noise_in = j_y * *sample_cov * j_y.transpose();
  }
  ParamJacobian omega_theta;
  for (size_t j = 0; j < intervals.dt_s.size(); ++j) {
    const double dt = intervals.dt_s[j];
    const Eigen::Vector3d omega =
        CorrectWithJacobian(params, intervals.y_mid[j], with_jacobian ? &omega_theta : nullptr);
    const Eigen::Vector3d phi = omega * dt;
    const double theta2 = phi.squaredNorm();
    double a, b, c;
    SO3Coefficients(theta2, &a, &b, &c);
    const Eigen::Matrix3d e = Compose(phi, 1 - b * theta2, a, b);
    if (with_jacobian || sample_cov != nullptr) {
      const Eigen::Matrix3d jr = Compose(phi, 1 - c * theta2, -b, c);
      if (with_jacobian) {
        out.J_phi_theta = e.transpose() * out.J_phi_theta + (jr * dt) * omega_theta;
      }
      if (sample_cov != nullptr) {
        out.noise_cov =
            e.transpose() * out.noise_cov * e + (dt * dt) * (jr * noise_in * jr.transpose());
      }
    }
    out.R = out.R * e;
  }
  return out;
}

}  // namespace chambercal
