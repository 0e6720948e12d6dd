// The `fit` stage: per-plateau estimation of both sensors from plateaus.json.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "fit/static_fit.h"

namespace chambercal {

struct FitStageOptions {
  // Train/test split of the pose plan ids (the paper uses 14/13 of 27):
  // kEvenOdd trains on even ids and tests on odd ids; kAll trains on every
  // pose (no test residuals); kExplicit tests on `test_poses` and trains on
  // the rest.
  enum class Split { kEvenOdd, kAll, kExplicit };
  Split split = Split::kEvenOdd;
  std::vector<int> test_poses;
  // Local gravity [m/s^2]; 0 takes plateaus.json's gravity_mps2.
  double gravity_mps2 = 0;
  // Nominal parameters per sensor (from the sensor profile): bound the
  // sensitivities and define the "before calibration" residuals.
  std::array<std::optional<SensorParams>, 2> nominal;
  // Per-sample noise covariance per sensor for the Cramer-Rao bound (from the
  // profile's noise density and the sample rate); default: pooled estimate.
  std::array<std::optional<Eigen::Matrix3d>, 2> noise_sample_cov;
  StaticFitOptions estimator;
};

struct FitStageSummary {
  int plateaus = 0;
  int fits = 0;            // plateaus x sensors
  int not_converged = 0;   // fits whose solver status is not usable
  int total_iterations = 0;
  double seconds = 0;
  std::vector<std::string> warnings;
  std::string BriefReport() const;
};

// Fits every plateau. Throws chambercal::Error for unobservable pose sets or
// inconsistent input; a solver that does not converge is recorded in the
// artifact (status, converged = false) and counted in the summary.
FitArtifact FitPlateaus(const FitStageOptions& options, const PlateausArtifact& plateaus,
                        FitStageSummary* summary);

// True input of a pose for a sensor, platform frame, SI units.
Eigen::Vector3d TrueInput(Sensor sensor, const Pose& pose, double gravity_mps2);

}  // namespace chambercal
