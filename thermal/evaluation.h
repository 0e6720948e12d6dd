// Accuracy of a temperature model against a known truth (simulated sweeps):
// the error of the compensated output across the tested range for a set of
// representative inputs, next to the model's own propagated 1-sigma band.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/artifacts.h"

namespace chambercal {

struct AccuracyOptions {
  // Temperature grid step [degC] across the model's range [t_min_c, t_max_c]
  // (both ends included).
  double step_c = 0.5;
  // Gyroscope inputs: +-rate_dps on each axis [deg/s].
  double rate_dps = 100;
  // Accelerometer inputs: +-gravity on each axis [m/s^2]; 0 takes the
  // truth's gravity.
  double gravity_mps2 = 0;
  // Compare in the frame in which T is upper triangular (the default
  // reference-free gauge, joint_fit.h): the truth is re-expressed at each
  // temperature with UpperTriangularGauge before comparing.
  bool upper_triangular_gauge = false;
};

// The six inputs +-magnitude along x, y, z (platform frame, SI units):
// accelerometer magnitude = gravity [m/s^2], gyroscope = rate [rad/s].
std::vector<Eigen::Vector3d> RepresentativeInputs(double magnitude);

struct AccuracyCurve {
  Sensor sensor = Sensor::kAccel;
  std::vector<double> temp_c;
  std::vector<Eigen::Vector3d> inputs;  // platform frame, SI
  // [temperature][input]: calibrated minus true input, and the model's
  // propagated 1-sigma per axis (Compensator::ApplyCovariance), SI units.
  std::vector<std::vector<Eigen::Vector3d>> error, sigma;

  // Per axis over temperatures and inputs: RMS error.
  Eigen::Vector3d RmsError() const;
};

// The truth's output for each input at each grid temperature, compensated
// with `model` (no clamping: the grid lies inside the model's range).
AccuracyCurve CompareWithTruth(const ThermalModel& model, const TruthArtifact& truth, Sensor sensor,
                               const AccuracyOptions& options);

}  // namespace chambercal
