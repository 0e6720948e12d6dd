// The sensor model of the seed paper (eq. 1-5), shared by every stage.
//
//   s_meas = K * inv(T) * s_true + b                               (eq. 3, 4)
//
// s_true is in the platform frame, in SI units (m/s^2 or rad/s); s_meas in
// the sensor's output units (counts, or SI when the log is already in SI).
// K = diag(k_x, k_y, k_z) [output units per SI unit], b [output units],
// T from six small misalignment angles [rad] exactly as eq. 1:
//
//   T = [[ 1,        -alpha_yz,  alpha_zy ],
//        [ alpha_xz,  1,        -alpha_zx ],
//        [-alpha_xy,  alpha_yx,  1        ]]
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <string_view>

namespace chambercal {

enum class Sensor { kAccel = 0, kGyro = 1 };
inline constexpr std::array<Sensor, 2> kSensors = {Sensor::kAccel, Sensor::kGyro};
inline constexpr int kNumParams = 12;

using ParamVector = Eigen::Matrix<double, kNumParams, 1>;
using ParamMatrix = Eigen::Matrix<double, kNumParams, kNumParams>;
using ParamJacobian = Eigen::Matrix<double, 3, kNumParams>;

// "accel" / "gyro".
const char* SensorName(Sensor sensor);
// Parses "accel" / "gyro"; returns false otherwise.
bool ParseSensorName(std::string_view name, Sensor* sensor);

// Parameter names in the order of eq. 5 (the order of ParamVector):
// k_x k_y k_z b_x b_y b_z alpha_xy alpha_xz alpha_yx alpha_yz alpha_zx alpha_zy.
const std::array<const char*, kNumParams>& ParamNames();
// Index of a parameter name, or -1.
int ParamIndex(std::string_view name);

// Indices into ParamVector.
enum ParamIndexes : int {
  kKx = 0, kKy, kKz, kBx, kBy, kBz,
  kAlphaXY, kAlphaXZ, kAlphaYX, kAlphaYZ, kAlphaZX, kAlphaZY,
};

struct SensorParams {
  Eigen::Vector3d k = Eigen::Vector3d::Ones();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  // alpha_xy, alpha_xz, alpha_yx, alpha_yz, alpha_zx, alpha_zy [rad].
  Eigen::Matrix<double, 6, 1> alpha = Eigen::Matrix<double, 6, 1>::Zero();

  ParamVector ToVector() const;
  static SensorParams FromVector(const ParamVector& theta);

  // T of eq. 1.
  Eigen::Matrix3d T() const;
  // M = K * inv(T): the linear part of the model.
  Eigen::Matrix3d M() const;

  // Model output for a true input (eq. 3). If J_meas_theta is non-null it
  // receives d(s_meas)/d(theta), 3x12; J_meas_true receives K*inv(T).
  Eigen::Vector3d Predict(const Eigen::Vector3d& s_true, ParamJacobian* J_meas_theta = nullptr,
                          Eigen::Matrix3d* J_meas_true = nullptr) const;

  // Inverse model: the calibrated value T * inv(K) * (s_meas - b), in the
  // platform frame and SI units (the quantity compared with s_true in eq. 6).
  Eigen::Vector3d Correct(const Eigen::Vector3d& s_meas) const;

  // Exact decomposition of a general affine map s_meas = M s_true + b into the
  // 12 parameters: k_i = 1 / inv(M)_ii, T = inv(M) K. Returns false when M is
  // singular or a k_i is not finite.
  static bool FromAffine(const Eigen::Matrix3d& M, const Eigen::Vector3d& b, SensorParams* out);
};

// The parameters of the same sensor expressed in the rotated platform frame
// in which T is upper triangular (alpha_xy = alpha_xz = alpha_yx = 0; the
// default reference-free gauge): y = K inv(T) s is unchanged when s is
// rotated with the frame. `rotation` receives R with s' = R s.
SensorParams UpperTriangularGauge(const SensorParams& params, Eigen::Matrix3d* rotation = nullptr);

}  // namespace chambercal
