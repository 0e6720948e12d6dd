// Kalibr's IMU noise file (imu.yaml) from the Allan analysis of one plateau.
//
// Kalibr (kalibr_calibrate_imu_camera) models each axis of each sensor as
//   measured = true + b(t) + n(t),  n white of strength sigma_n,
//   b a random walk driven by white noise of strength sigma_b,
// continuous time, and reads five numbers:
//   accelerometer_noise_density  sigma_n  [m/s^2/sqrt(Hz)]
//   accelerometer_random_walk    sigma_b  [m/s^3/sqrt(Hz)]
//   gyroscope_noise_density      sigma_n  [rad/s/sqrt(Hz)]
//   gyroscope_random_walk        sigma_b  [rad/s^2/sqrt(Hz)]
//   update_rate                  [Hz]      and rostopic (a placeholder here).
// On the Allan deviation these are the -1/2-slope line ADEV = N / sqrt(tau)
// (N = sigma_n, the plateau's white_noise_density) and the +1/2-slope line
// ADEV = K sqrt(tau / 3) (K = sigma_b, IEEE Std 952 annex C).
//
// K is read off the curve where it rises with slope +1/2: the points past
// the curve minimum whose adjacent log-log segment slopes average within
// KalibrOptions::slope_tolerance of +1/2 (at least two of them), fitted with
// the slope fixed (geometric mean of ADEV sqrt(3 / tau)). A static interval
// usually ends before that region; then the file says so in a comment and
// carries the upper bound min over tau of ADEV(tau) sqrt(3 / tau): a random
// walk of strength K alone contributes K^2 tau / 3 to the Allan variance at
// every tau, so K cannot exceed it (the bound is as uncertain as the curve's
// last points). Kalibr needs a positive number; an upper bound keeps its
// bias model from being over-confident.
//
// Output units to SI: divided per axis by the model's scale k at the
// plateau's temperature (K is in output units per SI unit, whatever the
// log's units). Kalibr takes one value per sensor: the largest of the three
// axes (the per-axis values are in the comments).
#pragma once

#include <array>
#include <string>

#include "core/artifacts.h"

namespace chambercal {

struct KalibrOptions {
  // Temperature [degC]: the plateau with an Allan analysis nearest to it is used.
  double temp_c = 25;
  std::string rostopic = "/imu0";
  // Random-walk region: |mean adjacent slope - 1/2| <= this.
  double slope_tolerance = 0.2;
};

struct KalibrSensorNoise {
  Eigen::Vector3d noise_density = Eigen::Vector3d::Zero();  // SI/sqrt(Hz), per axis
  Eigen::Vector3d random_walk = Eigen::Vector3d::Zero();    // SI/s/sqrt(Hz), per axis
  // Per axis: true when K was fitted on a +1/2 region, false when it is the
  // upper bound.
  std::array<bool, 3> random_walk_measured{false, false, false};
};

struct KalibrNoise {
  int plateau = 0;    // Plateau::index
  double temp_c = 0;  // its temperature
  double update_rate_hz = 0;
  std::array<KalibrSensorNoise, 2> sensor;  // index by Sensor
};

// Random-walk strength K [curve units/sqrt(s)] of one axis's curve and
// whether it was fitted (true) or is the upper bound (false). Throws
// chambercal::Error (kInput) for an empty curve.
double BiasRandomWalk(const std::vector<double>& tau_s, const std::vector<double>& adev,
                      double slope_tolerance, bool* measured);

// The noise of the plateau nearest options.temp_c, in SI units. Throws
// chambercal::Error (kInput) when no plateau has an Allan analysis, or the
// units of the model and the plateaus differ.
KalibrNoise ComputeKalibrNoise(const PlateausArtifact& plateaus, const ThermalModel& model,
                               const KalibrOptions& options);

// imu.yaml text, and the same written atomically.
std::string FormatKalibr(const KalibrNoise& noise, const std::string& unit_id,
                         const KalibrOptions& options);
void WriteKalibr(const KalibrNoise& noise, const std::string& unit_id, const KalibrOptions& options,
                 const std::string& path);

}  // namespace chambercal
