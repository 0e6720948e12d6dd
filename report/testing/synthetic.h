// Synthetic artifacts for the report's tests and benchmark: a consumer-grade
// unit (MPU-6050-like: 16384 LSB/g, 131 LSB/(°/s)) swept over -40..85 °C.
// Everything is deterministic (own generator, fixed seed), so figures
// rendered from it are reproducible byte for byte.
#pragma once

#include <map>
#include <string>

#include "core/artifacts.h"

namespace chambercal::report::testing {

struct SyntheticOptions {
  std::string unit_id = "IMU-0042";
  std::string sensor_profile = "mpu6050";
  std::map<std::string, std::string> metadata = {
      {"operator", "lab A"}, {"chamber", "TC-7"}, {"fixture", "cube-3"}};
  // Plateau setpoints [°C]: heating -40..85, then cooling back to 25.
  std::vector<double> setpoints_c = {-40, -20, 0, 25, 45, 65, 85, 55, 25};
  // Index (into setpoints_c) of a plateau whose fits did not converge, or -1.
  int not_converged_plateau = -1;
  bool with_noise = true;
  // Multiplies the accelerometer bias offset at T_ref (x axis), to make a unit fail.
  double accel_bias_scale = 1.0;
  unsigned seed = 7;
};

struct SyntheticUnit {
  PlateausArtifact plateaus;
  FitArtifact fit;
  ThermalModel model;
};

SyntheticUnit MakeSyntheticUnit(const SyntheticOptions& options = {});

}  // namespace chambercal::report::testing
