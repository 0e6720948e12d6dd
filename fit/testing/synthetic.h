// Synthetic reference-free plateaus for tests, the Monte-Carlo study and the
// benchmarks: a unit rests in a sequence of orientations and turns between
// them; both sensors follow the paper's model (eq. 3-4) with white Gaussian
// noise and optional rounding to integer counts.
//
// Motion between orientations R_a and R_b (world_from_platform) is a turn
// about the fixed body axis phi = Log(R_a^T R_b) with the quintic smooth step
// s(u) = 10u^3 - 15u^4 + 6u^5: body rate omega(t) = phi s'(t/T) / T, zero at
// both ends; T = max(min_move_s, 1.875 |phi| / peak_rate). Every motion is a
// whole number of samples; its first sample is the last sample of the
// previous static interval and its last sample the first of the next one
// (the convention of MotionSegment in core/artifacts.h). The Earth's rate and
// centripetal acceleration are not modelled.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <random>
#include <vector>

#include "core/artifacts.h"
#include "core/pose_plan.h"
#include "core/sensor_model.h"
#include "fit/reference_free.h"
#include "fit/static_fit.h"

namespace chambercal::testing {

struct SyntheticOptions {
  double rate_hz = 100;           // sample rate [Hz]
  int static_samples = 400;       // samples per static interval (4 s at 100 Hz)
  double peak_rate_dps = 90;      // peak turn rate between poses [deg/s]
  double min_move_s = 0.5;        // shortest turn [s]
  double gravity_mps2 = 9.80665;  // local gravity [m/s^2]
  // Per-sample noise standard deviation per axis [output units].
  Eigen::Vector3d accel_sigma = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_sigma = Eigen::Vector3d::Zero();
  bool round_to_counts = true;  // integer outputs
  // Training split of the statics by index: all (false) or even indices
  // (true); a motion trains when its end static trains.
  bool even_odd_split = false;
};

// world_from_platform orientations with the plan's up vectors (R^T e_z = up)
// and yaws drawn uniformly from `yaw_seed`.
std::vector<Eigen::Matrix3d> OrientationsFromPlan(const PosePlan& plan, uint64_t yaw_seed);

struct SyntheticPlateau {
  ReferenceFreeData data;
  // True up vector at each static (platform frame).
  std::vector<Eigen::Vector3d> up;
  // The same samples as one plateau of a PlateausArtifact: the statics as
  // poses (ids = indices, no plan), the motions as MotionSegments.
  Plateau plateau;
};

// Simulates the sequence with noise from `seed`.
SyntheticPlateau SimulateReferenceFree(const SensorParams& accel, const SensorParams& gyro,
                                       const std::vector<Eigen::Matrix3d>& world_from_platform,
                                       const SyntheticOptions& options, uint64_t seed);

// Simulates straight into a plateau artifact (no pose plan, reference-free).
PlateausArtifact SimulateReferenceFreePlateaus(
    const SensorParams& accel, const SensorParams& gyro,
    const std::vector<Eigen::Matrix3d>& world_from_platform, const SyntheticOptions& options,
    uint64_t seed);

// The accelerometer the fit tests calibrate (counts per m/s^2 of an ADXL345,
// offsets of a few counts, misalignments of a few mrad).
SensorParams ExampleAccel();

// Pose means of `plan` drawn from `truth` with white noise of per-sample std
// `sigma` (counts) and n samples per pose: the mean's noise is sigma / sqrt(n),
// and the sample covariance is exactly sigma^2 I. Even pose ids train.
// With `lever_arm_m`, the accelerometer sits at r from the rate table's axis:
// every pose's PoseObservation::lever is set and its mean includes the
// centripetal specific force (without, lever stays zero: the paper's model).
std::vector<PoseObservation> ObservePoses(const SensorParams& truth, const PosePlan& plan,
                                          double sigma, int n, std::mt19937_64& rng,
                                          const std::optional<Eigen::Vector3d>& lever_arm_m = {});

}  // namespace chambercal::testing
