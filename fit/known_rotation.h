// Known-angle rotations (Ferraris et al. 1995; the turntable-free protocol
// of labs without a rate table) as gyroscope poses of the known-orientation
// fit (fit/static_fit.h).
//
// The plan says that between two static poses the fixture turns by a known
// angle theta about a fixed axis a (platform frame; PlanRotation), by hand
// at any rate. Over the turn's samples (t_0 the last sample of the pose
// before, t_n the first of the pose after, duration D) the true rate
// integrates to theta a, and the model being affine (eq. 3), the
// trapezoidal time average of the raw output is
//
//   ybar = (1/D) sum_j (y_j + y_j+1) / 2 dt_j = K inv(T) (theta a / D) + b .
//
// So a turn is one more pose of eq. 6, with true rate theta a / D and mean
// ybar: K and the misalignments come from the turns, b from the static
// poses (true rate zero), and the estimate, its covariance and its
// Cramer-Rao bound are those of the static fit. Three turns about
// independent axes determine K inv(T).
//
// Why the per-axis integral and not the integrated rotation matrix
// (fit/rotation.h IntegrateRotation): over a full turn the rotation matrix is
// the identity whatever the misalignment (an error across the axis turns
// with the frame and integrates to zero over 360 degrees), so it carries
// only the scale along the axis; the known axis carries the rest.
//
// The turn's specific force (for the gyroscope's g-sensitivity, fit/
// g_sensitivity.h) is g times the up vector turning with the fixture,
// averaged with the same trapezoid weights; the angle at each sample comes
// from the raw output's share of the turn's total.
//
// fit.json lists each turn's residual with kind "rotation" (its mean
// calibrated rate minus angle axis / duration, deg/s) and pose = the turn's
// `to` pose.
//
// Noise: white output noise of per-sample covariance S gives ybar the
// covariance S sum_i w_i^2 (w_i the trapezoid weight of sample i, summing to
// 1); the observation states it as the plateau's pooled static covariance
// over n_samples = floor(1 / sum_i w_i^2) (n for n + 1 even samples, to
// within one sample).
#pragma once

#include <vector>

#include "core/artifacts.h"
#include "fit/static_fit.h"

namespace chambercal {

// Appends the known-angle turns of `plateau` to the gyroscope's pose
// observations `obs` (its static poses): one per motion segment between
// consecutive poses whose plan ids are a rotation's from and to
// (PosePlan::rotations), in segment order, each with pose = the rotation's
// `to` id, train = true and sample_cov = the pooled sample covariance of
// the observations already in `obs`, and force_si the turn's mean specific
// force at local gravity `gravity_mps2`. Returns how many it appended (none
// when the plan has no rotations).
size_t AppendKnownRotations(const PosePlan& plan, const Plateau& plateau, double gravity_mps2,
                            std::vector<PoseObservation>* obs);

}  // namespace chambercal
