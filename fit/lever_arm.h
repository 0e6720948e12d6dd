// The rate-table lever arm of known-orientation accelerometer fits.
//
// A sensor at r [m] from the rate table's axis, on a platform turning at w,
// sees the specific force g up + w x (w x r) = g up + [w]x^2 r. At 200 deg/s
// and r = 3.7 cm the second term is 45 mg: a fit that takes it for gravity
// is biased by tens of sigma. r is geometry (the same for every pose), so it
// is fitted as 3 more parameters: y_i = M (s_i + W_i r) + b, W_i = [w_i]x^2.
// It is determined when the spins turn about at least two non-parallel axes
// ([w]x^2 has no component along w).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/artifacts.h"
#include "fit/static_fit.h"

namespace chambercal::fit_internal {

// True when the training spinning poses determine r: the smallest
// eigenvalue of sum_i W_i^T W_i is at least kLeverArmConditioning times the
// largest (spin axes at least ~2 degrees apart for two equal spins).
inline constexpr double kLeverArmConditioning = 1e-3;
bool LeverArmDetermined(const std::vector<const PoseObservation*>& train);

// How `mode` applies to `poses` (LeverArmUse, core/artifacts.h); throws
// Error(kNumerical) for kEstimate when r is not determined.
LeverArmUse ChooseLeverArm(StaticFitOptions::LeverArm mode, const std::vector<PoseObservation>& poses);

// The maximum-likelihood r jointly with (M, b), by Gauss-Newton in the affine
// coordinates [vec(M); b; r] from (m0, b0) at r = 0: whitened residuals
// whiten_i (y_i - M (s_i + W_i r) - b) of the training poses.
Eigen::Vector3d EstimateLeverArm(const std::vector<const PoseObservation*>& train,
                                 const std::vector<Eigen::Matrix3d>& whiten,
                                 const Eigen::Matrix3d& m0, const Eigen::Vector3d& b0);

}  // namespace chambercal::fit_internal
