// Offsets-only ramp fit (`fit --mode offsets`): a log held still in one
// orientation through a continuous temperature ramp (what PX4's and
// ArduPilot's own thermal-calibration procedures record), grouped into
// temperature bins by ingest's ramp mode (`ingest --ramp-bin-c W
// --ramp-split-runs`; each bin is a plateau). One still orientation of
// unknown attitude observes only how the offsets change with temperature;
// per plateau p (temperature T_p, mean output ybar_p over its pose runs,
// sample weighted):
//
//   gyroscope      b_p = ybar_p: the true rate is zero. Earth's rate
//                  (|omega_E| = 7.292e-5 rad/s), projected by an unknown
//                  heading and latitude, stays in b: at most
//                  |row_a(M_ref)| |omega_E| on axis a (OffsetsFitSummary::
//                  earth_rate_bound), an absolute offset otherwise;
//   accelerometer  b_p = ybar_p - M_ref(T_p) f + c: f = g u, u the direction
//                  the reference reads on average, unit(inv(M_ref(Tbar))
//                  (ybar - bbar_ref)), and c such that the sample-weighted
//                  mean of the b_p equals that of b_ref(T_p). The drift
//                  b_p - b_q is estimated (less the change of the 1 g
//                  reading the reference's K(T), inv(T(T)) predict); the
//                  level, the offset at any one temperature, is the
//                  reference's: with an unknown scale one orientation cannot
//                  separate it from K inv(T) g u (as in PX4's processing
//                  script, which takes out the log's median).
//
// M_ref = K_ref inv(T_ref) and b_ref are the reference parameters: an earlier
// full calibration's model (evaluated at T_p) or the profile's nominal ones.
// Every plateau's k and alpha are held at the reference (zero covariance,
// SensorFit::fixed_params), so that the thermal stage regresses b alone.
// The covariance of b_p is the runs' pooled sample covariance / n_p (white
// noise); f and c, common to all plateaus, are treated as exact (they move
// the level, not the drift, apart from M_ref(T_p) - M_ref(Tbar) times the
// error of f, second order).
#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"

namespace chambercal {

// FitArtifact::mode of an offsets-only ramp fit.
inline constexpr const char* kOffsetsFitMode = "offsets";
// SensorFit::gauge of its plateau fits: k and alpha held at a base model's
// values or at the profile's nominal ones.
inline constexpr const char* kOffsetsGaugeBase = "offsets_base_model";
inline constexpr const char* kOffsetsGaugeNominal = "offsets_nominal";

// Earth's rotation rate [rad/s] (WGS84).
inline constexpr double kEarthRateRadps = 7.292115e-5;

struct OffsetsFitOptions {
  // Reference parameters per sensor when no base model is given (the
  // profile's nominal calibration, fit_stage.h SetFromProfile). Used only
  // without `base`.
  std::array<std::optional<SensorParams>, 2> nominal;
  // An earlier full calibration of the unit (model.json, in the plateaus'
  // units); takes precedence over `nominal`. Not owned.
  const ThermalModel* base = nullptr;
  // Local gravity [m/s^2]; 0 takes plateaus.json's.
  double gravity_mps2 = 0;
  // Every pose run's accelerometer direction (under the reference) must lie
  // within this angle [deg] of the log's mean direction: one orientation.
  double max_orientation_change_deg = 2.0;
};

struct OffsetsFitSummary {
  int plateaus = 0;
  int pose_runs = 0;
  double temp_min_c = 0, temp_max_c = 0;
  std::string reference;  // "the base model (unit u1)" or "nominal (not calibrated)"
  // Largest error Earth's rate can leave in the gyroscope offset, per axis
  // [gyroscope output units]: |row_a(M_ref)| |omega_E| at the reference.
  Eigen::Vector3d earth_rate_bound = Eigen::Vector3d::Zero();
  std::string gyro_unit;
  std::vector<std::string> notes;
  std::string BriefReport() const;
};

// The per-plateau offsets of a still ramp log. Throws chambercal::Error:
// kUsage without a reference (no base model and no nominal parameters) or
// with a base model in other units, kInput for a plateau without poses, a
// rate-table pose or runs in different orientations. (The thermal stage
// judges whether the plateaus span enough temperature.)
FitArtifact FitOffsets(const OffsetsFitOptions& options, const PlateausArtifact& plateaus,
                       OffsetsFitSummary* summary);

}  // namespace chambercal
