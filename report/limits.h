// Pass/fail limits of a unit, and their evaluation.
//
// Limits file (JSON), every field optional except "format":
//
//   {
//     "format": "chambercal/limits/1",
//     "name": "MPU-6050 incoming inspection",    // shown in the report
//     "base_class": "consumer",   // start from this class's defaults (see
//                                 // DefaultLimitsForClass); omitted: start empty,
//                                 // so only the limits given below are checked
//     "require_converged": true,  // every plateau fit must have converged
//     "accel": {
//       "bias_max_mg": 80,                       // |b_i(T_ref)|, every axis
//       "bias_tempco_max_mg_per_c": 1.0,         // box-method bias drift, every axis
//       "sensitivity_nominal_lsb_per_g": 16384,  // nominal sensitivity ...
//       "sensitivity_tolerance_pct": 3,          // ... |k_i(T_ref)/nominal - 1| limit
//       "sensitivity_tempco_max_ppm_per_c": 250, // box-method, every axis
//       "misalignment_max_mrad": 35,             // |alpha_j(T_ref)|, all six angles
//       "residual_rms_max_mg": 10,               // after calibration, test poses, worst plateau
//       "compensated_error_max_mg": 10,          // thermal model vs per-plateau fits at 1 g, worst
//       plateau "noise_density_max_ug_per_rthz": 500,    // worst axis and plateau
//       "bias_instability_max_ug": 100,          // worst axis and plateau
//       "nonlinearity_max_pct": 0.5              // significant second-order scale term,
//                                                // % of the range covered, worst axis/plateau
//     },
//     "gyro": {
//       "bias_max_dps": 20, "bias_tempco_max_dps_per_c": 0.2,
//       "sensitivity_nominal_lsb_per_dps": 131, "sensitivity_tolerance_pct": 3,
//       "sensitivity_tempco_max_ppm_per_c": 400, "misalignment_max_mrad": 35,
//       "residual_rms_max_dps": 0.5, "compensated_error_max_dps": 0.5,
//       "noise_density_max_dps_per_rthz": 0.03, "bias_instability_max_dph": 50,
//       "nonlinearity_max_pct": 0.5
//     }
//   }
//
// A value of null removes a limit inherited from base_class. Unknown keys are
// an error (a misspelt limit would otherwise silently not be checked).
// "sensitivity_tolerance_pct" needs the nominal; units are those of
// report/quantities.h (mg, °/s, ppm/°C, mrad, µg/√Hz, (°/s)/√Hz, µg, °/h).
#pragma once

#include <array>
#include <string>
#include <vector>

#include "core/profile.h"
#include "report/quantities.h"

namespace chambercal::report {

// One sensor's limits; NaN = not checked. Units: accelerometer / gyroscope.
struct SensorLimits {
  double bias_max = kNaN;                    // [mg] / [°/s]
  double bias_tempco_max = kNaN;             // [mg/°C] / [(°/s)/°C]
  double sensitivity_nominal = kNaN;         // [LSB/g] / [LSB/(°/s)]
  double sensitivity_tolerance_pct = kNaN;   // [%]
  double sensitivity_tempco_max_ppm = kNaN;  // [ppm/°C]
  double misalignment_max_mrad = kNaN;       // [mrad]
  double residual_rms_max = kNaN;            // [mg] / [°/s]
  double compensated_error_max = kNaN;       // [mg] / [°/s]
  double noise_density_max = kNaN;           // [µg/√Hz] / [(°/s)/√Hz]
  double bias_instability_max = kNaN;        // [µg] / [°/h]
  // Nonlinearity in % of the input range the poses cover (fit/nonlinearity.h);
  // a unit fails when it is significant and above this.
  double nonlinearity_max_pct = kNaN;  // [%]
};

struct Limits {
  std::string name;    // e.g. "consumer MEMS (default)"
  std::string source;  // where they came from: the file path, or "default for <profile>"
  bool require_converged = true;
  std::array<SensorLimits, 2> sensor;
};

// Sensor classes with default limits (typical datasheet maxima of the class):
//   "consumer"   MPU-6050/6500/9250, ADXL345 + ITG-3200, LSM6DS*, BMI160 ...
//   "industrial" ICM-42688, BMI088, BMI270, IIM-* ...
//   "tactical"   Xsens MTi, ADIS16xxx, STIM, VN-100 ...
const std::vector<std::string>& SensorClasses();
// The class of a sensor profile name (case-insensitive substring match on the
// part numbers above, ignoring '-' and '_'); "consumer" (the loosest) when no
// part number is recognised. *recognised tells which case it was.
std::string SensorClassOf(const std::string& sensor_profile, bool* recognised = nullptr);
// Defaults of a class; throws chambercal::Error (kUsage) for an unknown class.
Limits DefaultLimitsForClass(const std::string& sensor_class);
// Defaults for a unit: DefaultLimitsForClass(SensorClassOf(sensor_profile)),
// refined by the part's own profile when given: bias_max = the profile's
// zero_offset_si, the nominal sensitivity and its tolerance from the profile
// (when all three axes share one nominal), noise_density_max = 1.5 x the
// profile's (typical) noise density, nonlinearity_max_pct = the profile's
// nonlinearity_pct when stated (else the class default, 0.5 %).
Limits DefaultLimits(const std::string& sensor_profile, const SensorProfile* profile = nullptr);

// Reads a limits file (schema above). Throws chambercal::Error: kIo when it
// cannot be read, kInput (with the file) for malformed content.
Limits ReadLimits(const std::string& path);
Limits ParseLimits(const std::string& text, const std::string& path);

enum class CheckStatus { kPass, kFail, kNotEvaluated };
const char* CheckStatusName(CheckStatus s);  // "PASS", "FAIL", "n/a"

// kLimit: the unit against a limit. kConsistency: whether the data fit the
// calibration model at all (fit's consistency gate); its failure says the
// data or the model is wrong, not the unit, and the calibration is void.
enum class CheckKind { kLimit, kConsistency };

struct Check {
  CheckKind kind = CheckKind::kLimit;
  std::string sensor;    // "accel", "gyro", or "unit"
  std::string name;      // what is checked
  std::string measured;  // formatted value with unit (worst axis/plateau)
  std::string limit;     // formatted limit with unit, e.g. "≤ 80 mg"
  std::string detail;    // where the worst value is (axis, plateau)
  CheckStatus status = CheckStatus::kNotEvaluated;
};

// Evaluates every limit that is set, and per sensor a kConsistency check
// when fit.json carries the consistency gate's result (it fails when any
// plateau fit is inconsistent). Limits whose quantity is missing (no
// noise statistics, no fit) give kNotEvaluated, which does not fail the unit.
std::vector<Check> EvaluateLimits(const Limits& limits, const UnitQuantities& q);
// True when no check failed.
bool Passed(const std::vector<Check>& checks);

}  // namespace chambercal::report
