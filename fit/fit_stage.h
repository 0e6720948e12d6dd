// The `fit` stage: per-plateau estimation of both sensors from plateaus.json.
//
// Known-orientation mode (the seed paper, eq. 6): every pose has a known up
// vector and rate-table rate (pose plan); each sensor is fitted on its own
// (fit/static_fit.h). Reference-free mode (Tedaldi et al. 2014): the poses of
// a plateau are static intervals with unknown orientation and the gyroscope
// samples between them (PlateausArtifact motion segments); the
// accelerometer is fitted to the gravity norm in a stated gauge and the
// gyroscope by integrating its rate between static poses
// (fit/reference_free.h).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/profile.h"
#include "fit/consistency.h"
#include "fit/nonlinearity.h"
#include "fit/reference_free.h"
#include "fit/static_fit.h"

namespace chambercal {

struct FitStageOptions {
  enum class Mode { kKnownOrientation, kReferenceFree };
  // kKnownOrientation needs a pose plan; kReferenceFree needs motion
  // segments between the static intervals (ingest with static detection).
  Mode mode = Mode::kKnownOrientation;
  // Train/test split of the pose ids. kAll (default) trains the delivered
  // calibration on every pose; its test error is then the cross-validated
  // one (SensorFit::rms_cv, known orientation). kEvenOdd trains on even ids
  // and tests on odd ids (the paper's 14/13 of 27, for reproducing it);
  // kExplicit tests on `test_poses` and trains on the rest. Reference-free mode: a static interval's id is its plan id
  // when ingest matched one, else its index in the plateau; a motion belongs
  // to the split of the static interval it ends at.
  enum class Split { kEvenOdd, kAll, kExplicit };
  Split split = Split::kAll;
  std::vector<int> test_poses;
  // Local gravity [m/s^2]; 0 takes plateaus.json's gravity_mps2.
  double gravity_mps2 = 0;
  // Nominal parameters per sensor (from the sensor profile): bound the
  // sensitivities, start the reference-free gyroscope and define the "before
  // calibration" residuals.
  std::array<std::optional<SensorParams>, 2> nominal;
  // Per-sample noise covariance per sensor for the Cramer-Rao bound (from the
  // profile's noise density and the sample rate, see NoiseSampleCovariance);
  // default: pooled estimate.
  std::array<std::optional<Eigen::Matrix3d>, 2> noise_sample_cov;
  // Estimator options of both modes (weighting, bounds, robust loss, Ipopt).
  StaticFitOptions estimator;
  // Per sensor: lower limit on each noise variance [output units^2], the
  // quantisation of the log's values (overrides estimator.variance_floor and
  // ReferenceFreeData::variance_floor). Negative: from the plateaus' units,
  // 1/12 (one count) for counts, else 0 (values with no known resolution);
  // SetFromProfile sets the profile's LSB^2 / 12 for logs in SI units.
  std::array<double, 2> variance_floor{-1, -1};
  // Per sensor: bound on the zero-input offset around the nominal bias
  // [m/s^2, rad/s] (overrides estimator.bias_bound_si and
  // reference_free.bias_bound_si); 0 = unbounded. SetFromProfile sets it.
  std::array<double, 2> bias_bound_si{0, 0};
  // Options only the reference-free mode uses.
  ReferenceFreeOptions reference_free;
  // Consistency gate of the known-orientation fits (p < 1e-6 by default; not
  // run in reference-free mode, whose gyroscope chi-square is not honest).
  ConsistencyOptions consistency;
  // Known orientation: estimate each sensor's second-order scale term at the
  // linear fit's solution and record it (SensorFit::nonlinearity,
  // fit/nonlinearity.h); the delivered model stays linear.
  bool check_nonlinearity = true;
  NonlinearityOptions nonlinearity;
};

// The mode as fit.json and the summary write it: "known_orientation" or
// "reference_free".
const char* FitModeName(FitStageOptions::Mode mode);

// The id fit.json gives the pose at `index` of a plateau: its plan id, or
// the index itself for a static interval no plan pose was matched to (-1).
inline int FitPoseId(const PoseStats& pose, size_t index) {
  return pose.pose >= 0 ? pose.pose : static_cast<int>(index);
}

struct FitStageSummary {
  FitStageOptions::Mode mode = FitStageOptions::Mode::kKnownOrientation;
  int plateaus = 0;
  int fits = 0;           // plateaus x sensors
  int not_converged = 0;  // fits whose solver status is not usable
  // Fits whose poses cannot determine the sensor (status not_determined,
  // SensorFit::reason); the plateau's other sensor is still fitted.
  int not_determined = 0;
  int inconsistent = 0;   // converged fits that failed the consistency gate
  int total_iterations = 0;
  int outlier_poses = 0;            // pose residuals flagged as outliers, all fits
  int derivative_check_errors = 0;  // with StaticFitOptions::solver.check_derivatives
  int lever_arm_estimates = 0;       // accelerometer fits that estimated the lever arm
  int lever_arm_excluded_poses = 0;  // spinning accelerometer poses left out, all plateaus
  int g_sensitivity_estimates = 0;   // gyroscope fits that estimated K_g
  int nonlinear_fits = 0;  // fits with a significant second-order scale term
  double seconds = 0;
  std::vector<std::string> notes;  // per plateau: what was estimated besides the 12 parameters
  std::vector<std::string> warnings;
  std::string BriefReport() const;
};

// Fits every plateau. A sensor whose poses cannot determine it is recorded
// as not_determined (converged = false, with the reason) and the other
// sensor is still fitted (reference-free mode fits both together: both are
// then not_determined); a solver that does not converge is recorded in the
// artifact (status, converged = false). Both are counted in the summary.
// Throws chambercal::Error for inconsistent input, and kNumerical when no
// sensor of any plateau is determined.
FitArtifact FitPlateaus(const FitStageOptions& options, const PlateausArtifact& plateaus,
                        FitStageSummary* summary);

// True input of a pose for a sensor, platform frame, SI units.
Eigen::Vector3d TrueInput(Sensor sensor, const Pose& pose, double gravity_mps2);

// The accelerometer's PoseObservation::lever of a plan pose (zero when static).
Eigen::Matrix3d LeverArmJacobianOf(const Pose& pose);

// Per-sample noise covariance [output units^2] from a white noise density
// [SI unit / sqrt(Hz)] per axis, the sensitivity [output units per SI unit]
// per axis and the sample rate [Hz]: sigma_i = density_i k_i sqrt(rate_hz)
// (Allan convention), plus q^2 / 12 per axis for an output quantised with
// step q [output units] (1 for integer counts, 0 for SI logs). The
// quantisation term is the variance a rounding stage adds when the noise
// spans more than about half a step, as it does for MEMS parts at full
// resolution; without it the bound is optimistic by up to 7 % in standard
// deviation for an ADXL345 at 100 Hz (0.74 count noise).
Eigen::Matrix3d NoiseSampleCovariance(const Eigen::Vector3d& density_si, const Eigen::Vector3d& k,
                                      double rate_hz, double quantization_step);

// Sets the nominal models, the Cramer-Rao noise and the bias bounds from a
// sensor profile (core/profile.h). `unit_per_si` per sensor: 0 when the log
// holds raw counts (nominal k = the profile's sensitivity, b = its zero
// code), else the output units per SI unit of an already-scaled log (k =
// that factor on every axis, b = 0). The per-sample noise is the profile's
// noise density at `rate_hz` in output units (NoiseSampleCovariance, with
// one-count quantisation for counts), and b is bounded by
// bias_bound_factor x the profile's typical zero offset (0: unbounded). For
// a scaled log the variance floor is the part's LSB^2 / 12 in output units.
void SetFromProfile(const SensorProfile& profile, const std::array<double, 2>& unit_per_si,
                    double rate_hz, double bias_bound_factor, FitStageOptions* options);

// The reference-free data of one plateau (statics from its poses, motions
// from its motion segments), split as `options` says. Throws kInput when a
// segment refers to a missing pose.
ReferenceFreeData ReferenceFreeDataOf(const FitStageOptions& options, const Plateau& plateau,
                                      double gravity_mps2);

}  // namespace chambercal
