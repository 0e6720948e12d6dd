// The gyroscope g-sensitivity of known-orientation fits.
//
// A MEMS gyroscope's offset moves with the specific force f it carries
// (~0.1 deg/s/g on the diagonal for the MPU-6050 / ITG-3200 class): the
// output model becomes omega_meas = K inv(T) omega + K_g f + b, K_g 3x3 in
// output units per m/s^2 (row = gyro axis, column = specific-force axis).
// A 12-parameter fit takes the offset's change between orientations for
// noise and is biased by several sigma. The static poses (omega = 0,
// f = g up) see b + K_g g up, so K_g is determined when their up vectors
// affinely span 3-D (at least 4 not in one plane); the rate poses then
// determine K inv(T). The model stays affine in [vec(M); b; K_g], so K_g is
// estimated in closed form jointly with (M, b) (unit robust weights) and
// K_g f taken off each pose mean before the 12-parameter solve.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/artifacts.h"
#include "fit/static_fit.h"

namespace chambercal::fit_internal {

// True when the static training poses (zero rate) determine K_g: the
// matrix of rows [f_i^T, 1], columns scaled to unit norm, has a smallest
// singular value of at least kGSensitivityConditioning times its largest.
inline constexpr double kGSensitivityConditioning = 1e-3;
bool GSensitivityDetermined(const std::vector<const PoseObservation*>& train);

// How `mode` applies to `poses` (GSensitivityUse, core/artifacts.h):
// kNone when no pose carries a specific force (the accelerometer).
GSensitivityUse ChooseGSensitivity(StaticFitOptions::GSensitivity mode,
                                   const std::vector<PoseObservation>& poses);

// The weighted least-squares K_g jointly with (M, b): whitened residuals
// whiten_i (y_i - M s_i - K_g f_i - b) of the training poses.
Eigen::Matrix3d EstimateGSensitivity(const std::vector<const PoseObservation*>& train,
                                     const std::vector<Eigen::Matrix3d>& whiten);

}  // namespace chambercal::fit_internal
