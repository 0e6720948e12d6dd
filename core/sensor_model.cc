#include "core/sensor_model.h"

#include <Eigen/LU>
#include <Eigen/QR>
#include <cmath>

namespace chambercal {

const char* SensorName(Sensor sensor) { return sensor == Sensor::kAccel ? "accel" : "gyro"; }

bool ParseSensorName(std::string_view name, Sensor* sensor) {
  if (name == "accel") {
    *sensor = Sensor::kAccel;
    return true;
  }
  if (name == "gyro") {
    *sensor = Sensor::kGyro;
    return true;
  }
  return false;
}

const std::array<const char*, kNumParams>& ParamNames() {
  static const std::array<const char*, kNumParams> kNames = {
      "k_x",      "k_y",      "k_z",      "b_x",      "b_y",      "b_z",
      "alpha_xy", "alpha_xz", "alpha_yx", "alpha_yz", "alpha_zx", "alpha_zy"};
  return kNames;
}

int ParamIndex(std::string_view name) {
  const auto& names = ParamNames();
  for (int i = 0; i < kNumParams; ++i) {
    if (name == names[i]) return i;
  }
  return -1;
}

ParamVector SensorParams::ToVector() const {
  ParamVector theta;
  theta << k, b, alpha;
  return theta;
}

SensorParams SensorParams::FromVector(const ParamVector& theta) {
  SensorParams p;
  p.k = theta.segment<3>(0);
  p.b = theta.segment<3>(3);
  p.alpha = theta.segment<6>(6);
  return p;
}

namespace {

// dT/d(alpha_j) for j = 0..5 in the order alpha_xy, alpha_xz, alpha_yx,
// alpha_yz, alpha_zx, alpha_zy (eq. 1).
Eigen::Matrix3d DTDAlpha(int j) {
  Eigen::Matrix3d d = Eigen::Matrix3d::Zero();
  switch (j) {
    case 0: d(2, 0) = -1; break;  // alpha_xy
    case 1: d(1, 0) = 1; break;   // alpha_xz
    case 2: d(2, 1) = 1; break;   // alpha_yx
    case 3: d(0, 1) = -1; break;  // alpha_yz
    case 4: d(1, 2) = -1; break;  // alpha_zx
    case 5: d(0, 2) = 1; break;   // alpha_zy
  }
  return d;
}

}  // namespace

Eigen::Matrix3d SensorParams::T() const {
  const double a_xy = alpha[0], a_xz = alpha[1], a_yx = alpha[2];
  const double a_yz = alpha[3], a_zx = alpha[4], a_zy = alpha[5];
  Eigen::Matrix3d t;
  t << 1, -a_yz, a_zy,  //
      a_xz, 1, -a_zx,   //
      -a_xy, a_yx, 1;
  return t;
}

Eigen::Matrix3d SensorParams::M() const { return k.asDiagonal() * T().inverse(); }

Eigen::Vector3d SensorParams::Predict(const Eigen::Vector3d& s_true, ParamJacobian* J_meas_theta,
                                      Eigen::Matrix3d* J_meas_true) const {
  const Eigen::Matrix3d t_inv = T().inverse();
  const Eigen::Vector3d u = t_inv * s_true;  // true input on the sensitivity axes
  if (J_meas_theta != nullptr) {
    J_meas_theta->setZero();
    for (int i = 0; i < 3; ++i) (*J_meas_theta)(i, kKx + i) = u[i];
    J_meas_theta->block<3, 3>(0, kBx).setIdentity();
    // d(inv(T))/da = -inv(T) dT/da inv(T).
    const Eigen::Matrix3d k_t_inv = k.asDiagonal() * t_inv;
    for (int j = 0; j < 6; ++j) {
      J_meas_theta->col(kAlphaXY + j) = -k_t_inv * (DTDAlpha(j) * u);
    }
  }
  if (J_meas_true != nullptr) *J_meas_true = k.asDiagonal() * t_inv;
  return k.cwiseProduct(u) + b;
}

Eigen::Vector3d SensorParams::Correct(const Eigen::Vector3d& s_meas) const {
  return T() * (s_meas - b).cwiseQuotient(k);
}

bool SensorParams::FromAffine(const Eigen::Matrix3d& M, const Eigen::Vector3d& b,
                              SensorParams* out) {
  Eigen::FullPivLU<Eigen::Matrix3d> lu(M);
  if (!lu.isInvertible()) return false;
  const Eigen::Matrix3d m_inv = lu.inverse();
  SensorParams p;
  for (int i = 0; i < 3; ++i) {
    p.k[i] = 1.0 / m_inv(i, i);
    if (!std::isfinite(p.k[i])) return false;
  }
  const Eigen::Matrix3d t = m_inv * p.k.asDiagonal();
  p.alpha[0] = -t(2, 0);  // alpha_xy
  p.alpha[1] = t(1, 0);   // alpha_xz
  p.alpha[2] = t(2, 1);   // alpha_yx
  p.alpha[3] = -t(0, 1);  // alpha_yz
  p.alpha[4] = -t(1, 2);  // alpha_zx
  p.alpha[5] = t(0, 2);   // alpha_zy
  p.b = b;
  *out = p;
  return true;
}

SensorParams UpperTriangularGauge(const SensorParams& params, Eigen::Matrix3d* rotation) {
  // inv(M) = T inv(K); in the frame s' = R s: inv(M') = R T inv(K) = T' inv(K')
  // with T' unit upper triangular, i.e. the QR factorisation inv(M) = Q Rf,
  // R = Q^T (signs chosen so that diag(Rf) > 0).
  const Eigen::Matrix3d a = params.T() * params.k.cwiseInverse().asDiagonal();
  Eigen::HouseholderQR<Eigen::Matrix3d> qr(a);
  Eigen::Matrix3d q = qr.householderQ();
  Eigen::Matrix3d rf = qr.matrixQR().triangularView<Eigen::Upper>();
  for (int i = 0; i < 3; ++i) {
    if (rf(i, i) < 0) {
      rf.row(i) *= -1;
      q.col(i) *= -1;
    }
  }
  SensorParams out;
  out.b = params.b;
  out.k = rf.diagonal().cwiseInverse();
  const Eigen::Matrix3d t = rf * out.k.asDiagonal();
  out.alpha << -t(2, 0), t(1, 0), t(2, 1), -t(0, 1), -t(1, 2), t(0, 2);
  out.alpha[0] = out.alpha[1] = out.alpha[2] = 0;  // exactly zero (round-off)
  if (rotation) *rotation = q.transpose();
  return out;
}

}  // namespace chambercal
