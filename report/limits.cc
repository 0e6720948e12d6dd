#include "report/limits.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "report/text.h"

namespace chambercal::report {
namespace {

using Json = nlohmann::json;

constexpr const char* kLimitsFormat = "chambercal/limits/1";

// Key of each SensorLimits field in the file, per sensor.
struct FieldKey {
  double SensorLimits::*field;
  const char* accel_key;
  const char* gyro_key;
};

const std::vector<FieldKey>& FieldKeys() {
  static const std::vector<FieldKey> keys = {
      {&SensorLimits::bias_max, "bias_max_mg", "bias_max_dps"},
      {&SensorLimits::bias_tempco_max, "bias_tempco_max_mg_per_c", "bias_tempco_max_dps_per_c"},
      {&SensorLimits::sensitivity_nominal, "sensitivity_nominal_lsb_per_g",
       "sensitivity_nominal_lsb_per_dps"},
      {&SensorLimits::sensitivity_tolerance_pct, "sensitivity_tolerance_pct",
       "sensitivity_tolerance_pct"},
      {&SensorLimits::sensitivity_tempco_max_ppm, "sensitivity_tempco_max_ppm_per_c",
       "sensitivity_tempco_max_ppm_per_c"},
      {&SensorLimits::misalignment_max_mrad, "misalignment_max_mrad", "misalignment_max_mrad"},
      {&SensorLimits::residual_rms_max, "residual_rms_max_mg", "residual_rms_max_dps"},
      {&SensorLimits::compensated_error_max, "compensated_error_max_mg",
       "compensated_error_max_dps"},
      {&SensorLimits::noise_density_max, "noise_density_max_ug_per_rthz",
       "noise_density_max_dps_per_rthz"},
      {&SensorLimits::bias_instability_max, "bias_instability_max_ug", "bias_instability_max_dph"},
      {&SensorLimits::nonlinearity_max_pct, "nonlinearity_max_pct", "nonlinearity_max_pct"},
  };
  return keys;
}

std::string Normalise(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '-' || c == '_' || c == ' ') continue;
    out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  return out;
}

bool Set(double v) { return std::isfinite(v); }

std::string Fmt(double v) { return FormatCompact(v, 3); }

}  // namespace

const std::vector<std::string>& SensorClasses() {
  static const std::vector<std::string> classes = {"consumer", "industrial", "tactical"};
  return classes;
}

std::string SensorClassOf(const std::string& sensor_profile, bool* recognised) {
  static const std::vector<std::pair<const char*, const char*>> kParts = {
      // More specific part numbers first (icm426 before icm2).
      {"icm426", "industrial"}, {"icm456", "industrial"}, {"bmi08", "industrial"},
      {"bmi270", "industrial"}, {"iim", "industrial"},    {"asm330", "industrial"},
      {"xsens", "tactical"},    {"mti", "tactical"},      {"adis", "tactical"},
      {"stim", "tactical"},     {"vn100", "tactical"},    {"epson", "tactical"},
      {"mpu", "consumer"},      {"adxl", "consumer"},     {"itg", "consumer"},
      {"lsm", "consumer"},      {"l3g", "consumer"},      {"bmi160", "consumer"},
      {"icm2", "consumer"},     {"consumer", "consumer"}, {"industrial", "industrial"},
      {"tactical", "tactical"},
  };
  const std::string p = Normalise(sensor_profile);
  for (const auto& [part, cls] : kParts) {
    if (p.find(part) != std::string::npos) {
      if (recognised) *recognised = true;
      return cls;
    }
  }
  if (recognised) *recognised = false;
  return "consumer";
}

Limits DefaultLimitsForClass(const std::string& sensor_class) {
  Limits l;
  l.require_converged = true;
  SensorLimits& a = l.sensor[0];
  SensorLimits& g = l.sensor[1];
  // Typical datasheet maxima of the class (zero-g/zero-rate offset, their
  // drift, sensitivity drift, cross-axis sensitivity + package alignment,
  // noise density), with the post-calibration limits set from the same
  // parts' nonlinearity and rate-table accuracy.
  if (sensor_class == "consumer") {
    l.name = "consumer MEMS (default)";
    a = {80, 1.0, kNaN, kNaN, 250, 35, 10, 10, 500, kNaN};
    g = {20, 0.2, kNaN, kNaN, 400, 35, 0.5, 0.5, 0.03, kNaN};
  } else if (sensor_class == "industrial") {
    l.name = "industrial MEMS (default)";
    a = {40, 0.2, kNaN, kNaN, 100, 20, 3, 3, 200, kNaN};
    g = {2, 0.03, kNaN, kNaN, 300, 20, 0.2, 0.2, 0.02, kNaN};
  } else if (sensor_class == "tactical") {
    l.name = "tactical MEMS (default)";
    a = {10, 0.05, kNaN, kNaN, 50, 5, 1, 1, 100, 50};
    g = {0.5, 0.005, kNaN, kNaN, 100, 5, 0.05, 0.05, 0.01, 20};
  } else {
    throw Error(ErrorKind::kUsage, "unknown sensor class '" + sensor_class + "'",
                "use one of: consumer, industrial, tactical");
  }
  // Nonlinearity: a typical MEMS datasheet's +-0.5 % FS. For a quadratic
  // part the nonlinearity over the range the poses cover is at most that over
  // full scale (fit/nonlinearity.h), so a full-scale spec applies to it.
  a.nonlinearity_max_pct = g.nonlinearity_max_pct = 0.5;
  l.source = "default for class " + sensor_class;
  return l;
}

Limits DefaultLimits(const std::string& sensor_profile, const SensorProfile* profile) {
  bool recognised = false;
  const std::string cls = SensorClassOf(sensor_profile, &recognised);
  Limits l = DefaultLimitsForClass(cls);
  l.source = recognised ? "defaults of class " + cls + " (sensor profile '" + sensor_profile + "')"
                        : "sensor profile '" + sensor_profile +
                              "' not recognised: defaults of the loosest class (" + cls + ")";
  if (profile == nullptr) return l;
  constexpr double kRadToDeg = 180.0 / M_PI;
  for (Sensor s : kSensors) {
    const SensorChannelProfile& ch = profile->Channel(s);
    SensorLimits& sl = l.sensor[static_cast<int>(s)];
    const bool accel = s == Sensor::kAccel;
    if (ch.zero_offset_si > 0) sl.bias_max = SiToDisplay(s, ch.zero_offset_si);
    const Eigen::Vector3d& k = ch.sensitivity;
    if (k.allFinite() && k[0] > 0 && (k.array() == k[0]).all() && ch.sensitivity_tolerance > 0) {
      sl.sensitivity_nominal = accel ? k[0] * kStandardGravity : k[0] / kRadToDeg;
      sl.sensitivity_tolerance_pct = ch.sensitivity_tolerance * 100;
    }
    if (ch.nonlinearity_pct > 0) sl.nonlinearity_max_pct = ch.nonlinearity_pct;
    // Datasheet noise densities are typical values: allow 1.5x.
    if (ch.noise_density_si > 0) {
      sl.noise_density_max = 1.5 * (accel ? ch.noise_density_si / kStandardGravity * 1e6
                                          : ch.noise_density_si * kRadToDeg);
    }
  }
  l.name = cls + " MEMS, " + profile->name + " profile (default)";
  l.source += " with the part's profile " + profile->Identity();
  return l;
}

Limits ParseLimits(const std::string& text, const std::string& path) {
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::parse_error& e) {
    ThrowInput({path, 0, 0}, std::string("limits file is not valid JSON: ") + e.what(),
               "see the schema in report/limits.h");
  }
  if (!j.is_object()) ThrowInput({path, 0, 0}, "limits file must hold a JSON object");
  if (!j.contains("format") || j["format"] != kLimitsFormat) {
    ThrowInput({path, 0, 0}, std::string("limits file needs \"format\": \"") + kLimitsFormat + "\"",
               "add the format field; see report/limits.h");
  }
  Limits l;
  l.name = "custom";
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& key = it.key();
    if (key == "format" || key == "accel" || key == "gyro") continue;
    if (key == "name") {
      if (!it->is_string()) ThrowInput({path, 0, 0}, "\"name\" must be a string");
    } else if (key == "base_class") {
      if (!it->is_string()) ThrowInput({path, 0, 0}, "\"base_class\" must be a string");
      const std::string cls = it->get<std::string>();
      if (std::find(SensorClasses().begin(), SensorClasses().end(), cls) == SensorClasses().end()) {
        ThrowInput({path, 0, 0}, "unknown base_class '" + cls + "'",
                   "use one of: consumer, industrial, tactical");
      }
      l = DefaultLimitsForClass(cls);
    } else if (key == "require_converged") {
      if (!it->is_boolean())
        ThrowInput({path, 0, 0}, "\"require_converged\" must be true or false");
    } else {
      ThrowInput({path, 0, 0}, "unknown key \"" + key + "\" in limits file",
                 "allowed: format, name, base_class, require_converged, accel, gyro");
    }
  }
  if (j.contains("name")) l.name = j["name"].get<std::string>();
  if (j.contains("require_converged")) l.require_converged = j["require_converged"].get<bool>();
  for (Sensor s : kSensors) {
    const char* sname = SensorName(s);
    if (!j.contains(sname)) continue;
    const Json& sj = j[sname];
    if (!sj.is_object())
      ThrowInput({path, 0, 0}, std::string("\"") + sname + "\" must be an object");
    for (auto it = sj.begin(); it != sj.end(); ++it) {
      const FieldKey* match = nullptr;
      for (const FieldKey& fk : FieldKeys()) {
        if (it.key() == (s == Sensor::kAccel ? fk.accel_key : fk.gyro_key)) match = &fk;
      }
      if (match == nullptr) {
        std::string allowed;
        for (const FieldKey& fk : FieldKeys()) {
          allowed += (allowed.empty() ? "" : ", ") +
                     std::string(s == Sensor::kAccel ? fk.accel_key : fk.gyro_key);
        }
        ThrowInput({path, 0, 0},
                   std::string("unknown key \"") + it.key() + "\" in \"" + sname + "\"",
                   "allowed: " + allowed);
      }
      double& field = l.sensor[static_cast<int>(s)].*(match->field);
      if (it->is_null()) {
        field = kNaN;
      } else if (it->is_number() && std::isfinite(it->get<double>()) && it->get<double>() >= 0) {
        field = it->get<double>();
      } else {
        ThrowInput({path, 0, 0},
                   std::string("\"") + sname + "." + it.key() + "\" must be a number >= 0 or null");
      }
    }
    const SensorLimits& sl = l.sensor[static_cast<int>(s)];
    if (Set(sl.sensitivity_tolerance_pct) && !Set(sl.sensitivity_nominal)) {
      ThrowInput({path, 0, 0},
                 std::string("\"") + sname +
                     ".sensitivity_tolerance_pct\" needs the nominal "
                     "sensitivity",
                 "add the sensitivity_nominal_* key");
    }
  }
  l.source = path;
  return l;
}

Limits ReadLimits(const std::string& path) { return ParseLimits(ReadFile(path), path); }

const char* CheckStatusName(CheckStatus s) {
  switch (s) {
    case CheckStatus::kPass:
      return "PASS";
    case CheckStatus::kFail:
      return "FAIL";
    case CheckStatus::kNotEvaluated:
      return "n/a";
  }
  return "?";
}

namespace {

const char* const kAxis[] = {"x", "y", "z"};
const char* const kAlphaNames[] = {"alpha_xy", "alpha_xz", "alpha_yx",
                                   "alpha_yz", "alpha_zx", "alpha_zy"};

// Adds a "value <= limit" check on the worst of `values` (by absolute value).
template <size_t N>
void WorstAbsCheck(std::vector<Check>* out, const std::string& sensor, const std::string& name,
                   double limit, const std::array<double, N>& values, const char* const* labels,
                   const std::string& unit) {
  if (!Set(limit)) return;
  Check c;
  c.sensor = sensor;
  c.name = name;
  c.limit = "≤ " + Fmt(limit) + " " + unit;
  double worst = -1;
  size_t at = 0;
  bool all = true;
  for (size_t i = 0; i < N; ++i) {
    if (!Set(values[i])) {
      all = false;
      continue;
    }
    if (std::fabs(values[i]) > worst) {
      worst = std::fabs(values[i]);
      at = i;
    }
  }
  if (worst < 0 || !all) {
    c.measured = "n/a";
    c.detail = "not available";
    c.status = CheckStatus::kNotEvaluated;
  } else {
    c.measured = Fmt(values[at]) + " " + unit;
    c.detail = std::string("worst: ") + labels[at];
    c.status = worst <= limit ? CheckStatus::kPass : CheckStatus::kFail;
  }
  out->push_back(c);
}

void ScalarCheck(std::vector<Check>* out, const std::string& sensor, const std::string& name,
                 double limit, double value, const std::string& unit, const std::string& detail) {
  if (!Set(limit)) return;
  Check c;
  c.sensor = sensor;
  c.name = name;
  c.limit = "≤ " + Fmt(limit) + " " + unit;
  if (!Set(value)) {
    c.measured = "n/a";
    c.detail = "not available";
    c.status = CheckStatus::kNotEvaluated;
  } else {
    c.measured = Fmt(value) + " " + unit;
    c.detail = detail;
    c.status = value <= limit ? CheckStatus::kPass : CheckStatus::kFail;
  }
  out->push_back(c);
}

// Fails when any plateau fit failed the consistency gate; "not checked"
// when the gate ran on no plateau (reference-free fits, older fit.json).
void ConsistencyCheck(std::vector<Check>* out, const std::string& sensor,
                      const std::vector<PlateauQuantities>& plateaus) {
  const PlateauQuantities* worst = nullptr;
  int tested = 0, bad = 0;
  for (const PlateauQuantities& p : plateaus) {
    if (!Set(p.p_value)) continue;
    ++tested;
    bad += p.inconsistent ? 1 : 0;
    if (worst == nullptr || p.p_value < worst->p_value) worst = &p;
  }
  if (plateaus.empty()) return;
  Check c;
  c.kind = CheckKind::kConsistency;
  c.sensor = sensor;
  c.name = "data / model consistency (chi-square vs noise)";
  c.limit = "every plateau fit consistent";
  if (worst == nullptr) {
    c.measured = "not checked";
    c.detail = "no plateau fit ran the gate (reference-free fits are not gated)";
    c.status = CheckStatus::kNotEvaluated;
    out->push_back(c);
    return;
  }
  c.measured = bad == 0 ? "all " + std::to_string(tested) + " consistent"
                        : std::to_string(bad) + " of " + std::to_string(tested) + " inconsistent";
  c.detail = "worst: plateau " + std::to_string(worst->plateau) + ", " + worst->consistency;
  if (bad > 0) c.detail = "data or model wrong, not the unit; " + c.detail;
  c.status = bad == 0 ? CheckStatus::kPass : CheckStatus::kFail;
  out->push_back(c);
}

// The worst axis of the plateau fits' nonlinearity checks: the largest
// significant nonlinearity (else the largest one), failing when a significant
// one is above the limit. No row when no plateau fit ran the check (older
// fit.json, reference-free fits).
void NonlinearityCheck(std::vector<Check>* out, const std::string& sensor, double limit_pct,
                       const std::vector<PlateauQuantities>& plateaus) {
  if (!Set(limit_pct)) return;
  const AxisNonlinearity* worst = nullptr;
  int worst_plateau = 0, worst_axis = 0, checked = 0, significant = 0, above = 0;
  double p_threshold = 0;
  for (const PlateauQuantities& p : plateaus) {
    if (!p.nonlinearity) continue;
    ++checked;
    p_threshold = p.nonlinearity->p_threshold;
    significant += p.nonlinearity->AnySignificant() ? 1 : 0;
    for (int i = 0; i < 3; ++i) {
      const AxisNonlinearity& a = p.nonlinearity->axis[i];
      above += a.significant && std::fabs(a.pct) > limit_pct ? 1 : 0;
      const bool better = worst == nullptr || (a.significant && !worst->significant) ||
                          (a.significant == worst->significant &&
                           std::fabs(a.pct) > std::fabs(worst->pct));
      if (!better) continue;
      worst = &a;
      worst_plateau = p.plateau;
      worst_axis = i;
    }
  }
  if (worst == nullptr) return;
  Check c;
  c.sensor = sensor;
  c.name = "nonlinearity (second-order scale, % of the range the poses cover)";
  c.limit = "≤ " + Fmt(limit_pct) + " % when significant";
  c.measured = Fmt(worst->pct) + " ± " + FormatCompact(worst->pct_std, 2) + " %";
  c.detail = std::string("worst: ") + kAxis[worst_axis] + ", plateau " +
             std::to_string(worst_plateau) + ", z " + FormatFixed(worst->z, 1) + "; " +
             std::to_string(significant) + " of " + std::to_string(checked) +
             " plateau fits significant (false alarm " + FormatCompact(p_threshold, 2) +
             " per fit)";
  c.status = above == 0 ? CheckStatus::kPass : CheckStatus::kFail;
  out->push_back(c);
}

// The gyroscope's g-sensitivity at T_ref (no row without one). No sensor
// profile states a limit for it, so the row is informational (n/a).
void GSensitivityCheck(std::vector<Check>* out, const std::string& sensor,
                       const SensorQuantities& q) {
  if (!Set(q.g_sensitivity_max.value)) return;
  Check c;
  c.sensor = sensor;
  c.name = "g-sensitivity at T_ref (largest |K_g| entry, input-referred)";
  c.limit = "none (the profile states none)";
  c.measured = Fmt(q.g_sensitivity_max.value) + " ± " +
               FormatCompact(q.g_sensitivity_max.sigma, 2) + " (°/s)/g";
  c.detail = "entry " + q.g_sensitivity_entry +
             "; estimated with the gyroscope, compensated by "
             "apply, the C header and the JSON export (not by PX4 / ArduPilot)";
  c.status = CheckStatus::kNotEvaluated;
  out->push_back(c);
}

}  // namespace

std::vector<Check> EvaluateLimits(const Limits& limits, const UnitQuantities& q) {
  std::vector<Check> out;
  const std::string tref = FormatFixed(q.t_ref_c, 1) + " °C";
  for (Sensor s : kSensors) {
    const SensorQuantities& sq = q.sensor[static_cast<int>(s)];
    const SensorLimits& sl = limits.sensor[static_cast<int>(s)];
    const std::string sn = SensorName(s);
    ConsistencyCheck(&out, sn, sq.plateaus);
    if (limits.require_converged) {
      Check c;
      c.sensor = sn;
      c.name = "plateau fits converged";
      c.limit = "all";
      if (sq.plateaus.empty()) {
        c.measured = "n/a";
        c.detail = "no fit";
        c.status = CheckStatus::kNotEvaluated;
      } else {
        c.measured =
            std::to_string(sq.plateaus_converged) + " of " + std::to_string(sq.plateaus.size());
        std::string bad;
        for (const PlateauQuantities& p : sq.plateaus) {
          if (!p.converged) bad += (bad.empty() ? "" : ", ") + std::to_string(p.plateau);
        }
        c.detail = bad.empty() ? "" : "not converged: plateau " + bad;
        c.status = bad.empty() ? CheckStatus::kPass : CheckStatus::kFail;
      }
      out.push_back(c);
    }
    std::array<double, 3> bias{}, sens_dev{}, sens_box{}, bias_box{};
    for (int a = 0; a < 3; ++a) {
      bias[a] = sq.bias[a].value;
      sens_dev[a] = Set(sl.sensitivity_nominal)
                        ? (sq.sensitivity[a].value / sl.sensitivity_nominal - 1) * 100
                        : kNaN;
      sens_box[a] = sq.sensitivity_box_ppm[a];
      bias_box[a] = sq.bias_box[a];
    }
    std::array<double, 6> alpha{};
    for (int j = 0; j < 6; ++j) alpha[j] = sq.alpha_mrad[j].value;
    WorstAbsCheck(&out, sn, "bias at " + tref, sl.bias_max, bias, kAxis, sq.bias_unit);
    WorstAbsCheck(&out, sn, "bias drift (box)", sl.bias_tempco_max, bias_box, kAxis,
                  sq.bias_tempco_unit);
    if (Set(sl.sensitivity_nominal)) {
      WorstAbsCheck(
          &out, sn,
          "sensitivity vs nominal " + Fmt(sl.sensitivity_nominal) + " " + sq.sensitivity_unit,
          sl.sensitivity_tolerance_pct, sens_dev, kAxis, "%");
    }
    WorstAbsCheck(&out, sn, "sensitivity drift (box)", sl.sensitivity_tempco_max_ppm, sens_box,
                  kAxis, "ppm/°C");
    WorstAbsCheck(&out, sn, "misalignment at " + tref, sl.misalignment_max_mrad, alpha, kAlphaNames,
                  "mrad");

    auto worst_plateau = [&](double PlateauQuantities::*field) {
      double w = -1;
      int at = -1;
      for (const PlateauQuantities& p : sq.plateaus) {
        if (p.converged && Set(p.*field) && p.*field > w) {
          w = p.*field;
          at = p.plateau;
        }
      }
      return at < 0 ? std::string() : "worst: plateau " + std::to_string(at);
    };
    if (sq.rms_unit.empty() || sq.rms_unit == sq.error_unit) {
      ScalarCheck(&out, sn,
                  sq.test_is_cv ? "residual RMS after calibration (cross-validated)"
                                : "residual RMS after calibration (test poses)",
                  sl.residual_rms_max,
                  sq.rms_test_worst, sq.error_unit, worst_plateau(&PlateauQuantities::rms_test));
    } else if (Set(sl.residual_rms_max)) {
      // Reference-free gyroscope residuals are angles, not rates.
      Check c;
      c.sensor = sn;
      c.name = "residual RMS after calibration (test poses)";
      c.limit = "≤ " + Fmt(sl.residual_rms_max) + " " + sq.error_unit;
      c.measured = Fmt(sq.rms_test_worst) + " " + sq.rms_unit;
      c.detail = "residuals in " + sq.rms_unit + ", not comparable with the limit";
      c.status = CheckStatus::kNotEvaluated;
      out.push_back(c);
    }
    ScalarCheck(&out, sn,
                s == Sensor::kAccel
                    ? "thermal compensation error at 1 g"
                    : "thermal compensation error at " + Fmt(sq.reference_input) + " °/s",
                sl.compensated_error_max, sq.error_compensated_worst, sq.error_unit,
                worst_plateau(&PlateauQuantities::error_compensated));
    ScalarCheck(&out, sn, "noise density", sl.noise_density_max, sq.density_worst, sq.density_unit,
                sq.noise.empty() ? "" : "worst axis and plateau");
    ScalarCheck(&out, sn, "bias instability", sl.bias_instability_max, sq.instability_worst,
                sq.instability_unit, sq.noise.empty() ? "" : "worst axis and plateau");
    NonlinearityCheck(&out, sn, sl.nonlinearity_max_pct, sq.plateaus);
    GSensitivityCheck(&out, sn, sq);
  }
  return out;
}

bool Passed(const std::vector<Check>& checks) {
  for (const Check& c : checks) {
    if (c.status == CheckStatus::kFail) return false;
  }
  return true;
}

}  // namespace chambercal::report
