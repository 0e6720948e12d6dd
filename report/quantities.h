// Datasheet quantities: the artifacts' parameters, residuals and noise
// converted to the units a datasheet uses.
//
//   accelerometer: sensitivity k [out/(m/s²)] -> k * g_n [LSB/g] (out per g);
//                  bias b [out] -> b / k / g_n * 1000 [mg];
//                  residuals [m/s²] -> / g_n * 1000 [mg];
//                  noise density [out/√Hz] -> / k / g_n * 1e6 [µg/√Hz];
//                  velocity random walk [(m/s)/√h] = density [(m/s²)/√Hz] * 60;
//                  bias instability [out] -> [µg].
//   gyroscope:     k [out/(rad/s)] -> k * π/180 [LSB/(°/s)];
//                  b [out] -> b / k * 180/π [°/s]; residuals [rad/s] -> [°/s];
//                  noise density [(°/s)/√Hz]; angle random walk [°/√h] =
//                  density [(°/s)/√Hz] * 60; bias instability [°/h].
//   misalignment:  alpha [rad] -> [mrad]; its slope [µrad/°C].
//   thermal coefficients: sensitivity [ppm/°C] relative to k(T_ref); bias
//                  [mg/°C] or [(°/s)/°C].
//
// g_n is standard gravity (9.80665 m/s², the definition of 1 g in datasheets);
// the site's local gravity only enters the estimation, not unit conversion.
#pragma once

#include <array>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"

namespace chambercal::report {

inline constexpr double kStandardGravity = 9.80665;  // m/s² per g
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct ValueSigma {
  double value = kNaN;
  double sigma = kNaN;  // 1σ; NaN when unknown
};

// Options of ComputeQuantities().
struct QuantityOptions {
  // Angular rate magnitude [°/s] at which the gyroscope's compensation error
  // is evaluated. 0: the largest rate of the pose plan, or 100 °/s when the
  // plan has no rotating pose (or is not available).
  double reference_rate_dps = 0;
  // Number of temperatures at which the model is sampled over its validity
  // range to compute box-method thermal coefficients.
  int box_samples = 101;
  // Nominal output at zero input [counts] per sensor and axis (the sensor
  // profile's zero_counts: 0 for two's complement outputs, 2^(bits-1) for
  // offset binary). Subtracted from every bias before it is shown, so that a
  // bias reads as the offset from the ideal part.
  std::array<Eigen::Vector3d, 2> zero_counts{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
};

// One plateau's per-sensor fit outcome, in datasheet units.
struct PlateauQuantities {
  int plateau = 0;
  double temp_c = 0;
  PlateauDirection direction = PlateauDirection::kFirst;
  std::string status;
  bool converged = false;
  int iterations = 0;
  double cost = 0;
  // RMS residual in rms_unit, after and before calibration: the fit's own
  // display values when it states residual_unit, else rms_*_si converted to
  // mg or °/s.
  double rms_train = kNaN, rms_test = kNaN, rms_raw_train = kNaN, rms_raw_test = kNaN;
  std::string rms_unit;  // "mg", "°/s", or "°" (reference-free gyroscope motions)
  // A fit on every pose has no test poses: rms_test is then its
  // cross-validated (leave-one-pose-out) RMS when it has one (test_is_cv),
  // else NaN, and rms_raw_test is NaN.
  bool test_is_cv = false;
  // Worst-case error [mg at 1 g] or [°/s at the reference rate] of a
  // calibration with the thermal model evaluated at this plateau's
  // temperature ("compensated") and with the model frozen at T_ref
  // ("fixed"), against this plateau's own fit (see ComputeQuantities()).
  double error_compensated = kNaN, error_fixed = kNaN;
  // The fit's consistency gate (fit/consistency.h), when it ran: its
  // chi-square's upper-tail probability (NaN: not tested), whether it failed,
  // and the gate's result as text (ConsistencyText).
  double p_value = kNaN;
  bool inconsistent = false;
  std::string consistency;
  // The fit's nonlinearity check (fit/nonlinearity.h), when it ran.
  std::optional<NonlinearityFit> nonlinearity;
};

// Noise of one plateau (from its Allan deviation), datasheet units.
struct NoiseQuantities {
  int plateau = 0;
  double temp_c = 0;
  std::array<double, 3> density{kNaN, kNaN, kNaN};           // [µg/√Hz] / [(°/s)/√Hz]
  std::array<double, 3> random_walk{kNaN, kNaN, kNaN};       // VRW [(m/s)/√h] / ARW [°/√h]
  std::array<double, 3> bias_instability{kNaN, kNaN, kNaN};  // [µg] / [°/h]
  // The Allan curve converted to [µg] / [°/h], per axis, against tau_s.
  std::vector<double> tau_s;
  std::array<std::vector<double>, 3> adev;
};

struct SensorQuantities {
  Sensor sensor = Sensor::kAccel;
  std::string sensitivity_unit;  // "LSB/g", "LSB/(°/s)" (or "<unit>/g" for non-count logs)
  std::string bias_unit;         // "mg" or "°/s"
  std::string bias_tempco_unit;  // "mg/°C" or "(°/s)/°C"
  std::string density_unit, random_walk_unit, instability_unit, error_unit;

  // Thermal model at T_ref, with 1σ.
  std::array<ValueSigma, 3> sensitivity;
  std::array<ValueSigma, 3> bias;
  std::array<ValueSigma, 6> alpha_mrad;
  // Slope d/dT at T_ref, with 1σ: the c1 coefficient.
  std::array<ValueSigma, 3> sensitivity_slope_ppm;  // [ppm/°C]
  std::array<ValueSigma, 3> bias_slope;             // [mg/°C] / [(°/s)/°C]
  std::array<ValueSigma, 6> alpha_slope_urad;       // [µrad/°C]
  // Box-method thermal coefficients over the validity range:
  // (max - min) / (t_max - t_min) of the model curve.
  std::array<double, 3> sensitivity_box_ppm{kNaN, kNaN, kNaN};
  std::array<double, 3> bias_box{kNaN, kNaN, kNaN};
  std::array<int, kNumParams> order{};
  // Leave-one-plateau-out RMS of each parameter's model in display units
  // (ppm for k, bias unit for b, mrad for alpha).
  std::array<double, kNumParams> loo_rms{};

  double reference_input = 0;  // 1 g in m/s² (accel) or the reference rate [°/s] (gyro)
  // Gyroscope with a g-sensitivity model (ThermalModel::g_sensitivity): the
  // largest |entry| of K_g at T_ref referred to the input [(°/s)/g], signed,
  // with 1σ from the entries' c0 variances, and its name (g_xx ...); NaN
  // without one.
  ValueSigma g_sensitivity_max;
  std::string g_sensitivity_entry;

  std::vector<PlateauQuantities> plateaus;  // in FitArtifact order (empty without a fit)
  int plateaus_converged = 0;
  std::string rms_unit;  // unit of the rms_* values below (that of the converged plateaus)
  bool test_is_cv = false;  // some plateau's test RMS is its cross-validated one
  // Over the converged plateaus: worst (max) and RMS of the per-plateau values.
  double rms_test_worst = kNaN, rms_train_worst = kNaN;
  double rms_test_all = kNaN, rms_train_all = kNaN, rms_raw_test_all = kNaN,
         rms_raw_train_all = kNaN;
  double error_compensated_worst = kNaN, error_fixed_worst = kNaN;

  std::vector<NoiseQuantities> noise;  // plateaus with noise statistics
  double density_worst = kNaN, instability_worst = kNaN;
};

struct UnitQuantities {
  std::string unit_id;
  double t_ref_c = 25, t_min_c = 0, t_max_c = 0;
  std::array<SensorQuantities, 2> sensor;
  std::vector<std::string> warnings;
};

// Computes the datasheet quantities. `fit` and `plateaus` may be null (the
// fleet summary has only models for some units); the quantities that need
// them stay empty/NaN.
//
// Compensation error at a plateau of temperature T, for each sensor: with
// the plateau's fitted parameters theta_T taken as the truth, the error of a
// correction with parameters theta_c over 26 input directions u (6 faces,
// 12 edges, 8 corners) of magnitude m (1 g for the accelerometer, the
// reference rate for the gyroscope) is
//   max_u | Correct_{theta_c}(Predict_{theta_T}(m u)) - m u |
// with theta_c = model(T) ("compensated") or model(T_ref) ("fixed").
UnitQuantities ComputeQuantities(const ThermalModel& model, const FitArtifact* fit,
                                 const PlateausArtifact* plateaus,
                                 const QuantityOptions& options = {});

// Converts a residual or error in SI units (m/s² or rad/s) to the display
// unit (mg or °/s).
double SiToDisplay(Sensor sensor, double v_si);
// Converts a sensor output value (counts) to the display unit given the
// sensitivity k [out per SI unit].
double OutputToDisplay(Sensor sensor, double v_out, double k);
// Display label of a fit residual unit: "deg/s" -> "°/s", "deg" -> "°".
std::string ResidualUnitLabel(const std::string& unit);

}  // namespace chambercal::report
