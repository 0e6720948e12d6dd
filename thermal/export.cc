#include "thermal/export.h"

#include <Eigen/LU>
#include <Eigen/QR>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <tuple>
#include <utility>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {
namespace {

constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;
constexpr double kArduPilotReferenceC = 35.0;  // TEMP_REFERENCE of AP_InertialSensor_tempcal
constexpr double kArduPilotScale = 1e6;        // SCALE_FACTOR of AP_InertialSensor_tempcal

// A decimal in fixed notation with `sig` significant digits (9 make a float
// round-trip), so that every parameter loader reads it.
std::string Fixed(double v, int sig = 9) {
  if (v == 0) return "0.0";
  const int mag = static_cast<int>(std::floor(std::log10(std::abs(v))));
  const int decimals = std::clamp(sig - 1 - mag, 1, 40);
  char buf[96];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  return buf;
}

// A C floating literal that reads back to v.
std::string CDouble(double v) {
  std::string s = FormatDouble(v);
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

// Text from the model (unit id, method, units) inside the header's C
// comment: on one line (OneLine, as in the '#' comments of the parameter
// files, where a line break would start a parameter line), with "*/"
// (which would end the comment and make the rest code) and "/*" split by a
// blank.
std::string CComment(const std::string& s) {
  std::string out;
  for (char c : OneLine(s)) {
    if (!out.empty() && ((c == '/' && out.back() == '*') || (c == '*' && out.back() == '/'))) {
      out += ' ';
    }
    out += c;
  }
  return out;
}

bool IsCIdentifier(const std::string& s) {
  if (s.empty() || !(std::isalpha(static_cast<unsigned char>(s[0])) || s[0] == '_')) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_')) return false;
  }
  return true;
}

std::string Upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

double Cubic(const std::array<double, 4>& c, double x) {
  return c[0] + x * (c[1] + x * (c[2] + x * c[3]));
}

std::array<double, 4> AsFloat(std::array<double, 4> c) {
  for (double& v : c) v = static_cast<float>(v);
  return c;
}

std::vector<double> Grid(const ThermalModel& m, double step) {
  std::vector<double> t;
  const int n = static_cast<int>(std::floor((m.t_max_c - m.t_min_c) / step + 1e-9));
  for (int i = 0; i <= n; ++i) t.push_back(m.t_min_c + i * step);
  if (t.back() < m.t_max_c - 1e-9) t.push_back(m.t_max_c);
  return t;
}

// Driver scale of a sensor: the option, or 1 for SI models.
double DriverScale(const ThermalModel& model, const ExportOptions& o, Sensor s) {
  const int si = static_cast<int>(s);
  if (o.counts_per_si[si] > 0) return o.counts_per_si[si];
  if (model.units[si] != "counts") return 1.0;
  throw Error(ErrorKind::kUsage,
              std::string("the model's ") + SensorName(s) +
                  " is in counts; firmware offsets are in SI units of the driver's output",
              s == Sensor::kAccel
                  ? "pass --accel-counts-per-si (the driver's LSB per m/s^2, e.g. 26.105 for "
                    "256 LSB/g)"
                  : "pass --gyro-counts-per-si (the driver's LSB per rad/s, e.g. 823.6 for "
                    "14.375 LSB/(deg/s))");
}

// What a firmware export makes of one sensor: the offset (SI, driver units)
// it removes at temperature T, given the static calibration temperature.
struct FirmwareOffset {
  std::array<std::array<double, 4>, 3> poly;  // cubic in (T - origin_c), float-rounded
  double origin_c = 0;
  bool relative = false;  // ArduPilot: poly(T) - poly(T_cal) + model offset at T_cal
  double cal_temp_c = 0;
  Eigen::Vector3d static_offset = Eigen::Vector3d::Zero();  // model offset at T_cal (SI)

  Eigen::Vector3d At(double t) const {
    Eigen::Vector3d x;
    for (int a = 0; a < 3; ++a) {
      x[a] = Cubic(poly[a], t - origin_c);
      if (relative) x[a] += static_offset[a] - Cubic(poly[a], cal_temp_c - origin_c);
    }
    return x;
  }
};

// The specific forces [m/s^2] the residual's gyroscope inputs are also seen
// at: +-g along each axis when the model has a g-sensitivity, else none.
std::vector<Eigen::Vector3d> ResidualForces(const ThermalModel& model, Sensor sensor,
                                            double gravity_mps2) {
  std::vector<Eigen::Vector3d> out;
  if (sensor != Sensor::kGyro || !model.g_sensitivity) return out;
  for (int a = 0; a < 3; ++a) {
    out.push_back(gravity_mps2 * Eigen::Vector3d::Unit(a));
    out.push_back(-gravity_mps2 * Eigen::Vector3d::Unit(a));
  }
  return out;
}

// Every (input, force) pair; with no forces, each input with f = 0.
std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> InputPairs(
    const std::vector<Eigen::Vector3d>& inputs, const std::vector<Eigen::Vector3d>& forces) {
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> out;
  for (const Eigen::Vector3d& s : inputs) {
    if (forces.empty()) out.emplace_back(s, Eigen::Vector3d::Zero());
    for (const Eigen::Vector3d& f : forces) out.emplace_back(s, f);
  }
  return out;
}

ExportResidual Residual(const ThermalModel& model, Sensor sensor, const ExportOptions& o,
                        double s_drv, const FirmwareOffset& off, double cal_temp_c,
                        const Eigen::Vector3d* firmware_scale_si) {
  constexpr double kRadPerDeg = 1.0 / kDegPerRad;
  const double mag = sensor == Sensor::kAccel ? o.gravity_mps2 : o.rate_dps * kRadPerDeg;
  std::vector<Eigen::Vector3d> inputs;
  for (int a = 0; a < 3; ++a) {
    inputs.push_back(mag * Eigen::Vector3d::Unit(a));
    inputs.push_back(-mag * Eigen::Vector3d::Unit(a));
  }
  const SensorParams cal = model.Evaluate(sensor, cal_temp_c);
  const Eigen::Matrix3d m_cal_inv = cal.M().inverse();
  // Firmware's own static calibration: a diagonal scale (per axis, counts to
  // SI) taken at the calibration temperature, no misalignment.
  const Eigen::Vector3d scale =
      firmware_scale_si ? *firmware_scale_si : Eigen::Vector3d(s_drv * cal.k.cwiseInverse());
  // The gyroscope's g-sensitivity, which neither firmware carries: every
  // input is also seen at the 6 face-up orientations (f = g up).
  const std::vector<Eigen::Vector3d> forces = ResidualForces(model, sensor, o.gravity_mps2);
  ExportResidual r;
  double worst = -1;
  for (double t : Grid(model, o.step_c)) {
    const SensorParams p = model.Evaluate(sensor, t);
    const Eigen::Matrix3d m_inv = p.M().inverse();
    const Eigen::Vector3d removed = s_drv * off.At(t);  // counts (model units)
    r.offset_si = r.offset_si.cwiseMax((m_inv * (p.b - removed)).cwiseAbs());
    const Eigen::Matrix3d k_g = model.GSensitivityAt(t);
    for (const Eigen::Vector3d& f : forces) {
      r.offset_si = r.offset_si.cwiseMax((m_inv * (p.b - removed + k_g * f)).cwiseAbs());
    }
    for (const auto& [s, f] : InputPairs(inputs, forces)) {
      const Eigen::Vector3d y =
          forces.empty() ? p.Predict(s) : Eigen::Vector3d(p.Predict(s) + k_g * f);
      const Eigen::Vector3d drift = m_cal_inv * (y - removed) - s;
      const Eigen::Vector3d fw = ((y - removed) / s_drv).cwiseProduct(scale) - s;
      r.drift_si = r.drift_si.cwiseMax(drift.cwiseAbs());
      r.firmware_si = r.firmware_si.cwiseMax(fw.cwiseAbs());
      if (drift.norm() > worst) {
        worst = drift.norm();
        r.drift_worst_temp_c = t;
      }
    }
  }
  return r;
}

struct Param {
  std::string name, value;
  int type;  // MAV_PARAM_TYPE: 6 INT32, 9 REAL32
};

// One instance's parameters (TC_A<n>_*, TC_G<n>_*, the enables), its
// residuals and warnings in `sum`.
std::vector<Param> Px4Params(const ThermalModel& model, const ExportOptions& o,
                             ExportSummary* sum) {
  if (o.px4_instance < 0 || o.px4_instance > 2) {
    throw Error(ErrorKind::kUsage, "PX4 instance must be 0..2", "pass --px4-instance 0..2");
  }
  std::vector<Param> params;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const double s_drv = DriverScale(model, o, s);
    const std::string pre =
        std::string(s == Sensor::kAccel ? "TC_A" : "TC_G") + std::to_string(o.px4_instance) + "_";
    FirmwareOffset off;
    const auto poly = FirmwareOffsetPolynomial(model, s, s_drv, o.step_c);
    for (int a = 0; a < 3; ++a) off.poly[a] = AsFloat(poly[a]);
    off.origin_c = model.t_ref_c;
    const SensorParams at_ref = model.Evaluate(s, model.t_ref_c);
    Eigen::Vector3d scl;
    for (int a = 0; a < 3; ++a) scl[a] = static_cast<float>(s_drv / at_ref.k[a]);
    params.push_back({pre + "ID", std::to_string(o.px4_device_id[si]), 6});
    params.push_back({pre + "TMIN", Fixed(model.t_min_c), 9});
    params.push_back({pre + "TMAX", Fixed(model.t_max_c), 9});
    params.push_back({pre + "TREF", Fixed(model.t_ref_c), 9});
    for (int a = 0; a < 3; ++a) {
      for (int k = 0; k < 4; ++k) {
        params.push_back(
            {pre + "X" + std::to_string(k) + "_" + std::to_string(a), Fixed(off.poly[a][k]), 9});
      }
      params.push_back({pre + "SCL_" + std::to_string(a), Fixed(scl[a]), 9});
    }
    params.push_back({std::string(s == Sensor::kAccel ? "TC_A" : "TC_G") + "_ENABLE", "1", 6});
    sum->residual[si] = Residual(model, s, o, s_drv, off, model.t_ref_c, &scl);
    if (o.px4_device_id[si] == 0) {
      sum->warnings.push_back(pre +
                              "ID is 0: PX4 applies the compensation only to the sensor "
                              "with this device id; set it (--px4-" +
                              std::string(s == Sensor::kAccel ? "accel" : "gyro") + "-id)");
    }
  }
  sum->cal_temp_c = model.t_ref_c;
  return params;
}

// The parameter file of `instances` (instance number, its model) and their
// parameters: sorted by name, each once.
std::string Px4Text(const std::vector<std::pair<int, const ThermalModel*>>& instances,
                    std::vector<Param> params) {
  std::sort(params.begin(), params.end(),
            [](const Param& a, const Param& b) { return a.name < b.name; });
  params.erase(std::unique(params.begin(), params.end(),
                           [](const Param& a, const Param& b) { return a.name == b.name; }),
               params.end());
  std::ostringstream out;
  std::string methods;
  for (const auto& [n, model] : instances) {
    out << "# PX4 thermal compensation parameters (TC_A" << n << "_*, TC_G" << n << "_*) for unit "
        << OneLine(model->unit_id) << "\n";
    const std::string m = ModelMethodName(model->method);
    if (methods.find(m) == std::string::npos) methods += (methods.empty() ? "" : ", ") + m;
  }
  out << "# Generated by `chambercal export --format px4` from a " << methods
      << " model; corrected = (raw_si - X(T)) * SCL,\n"
      << "# X(T) = X0 + X1 dT + X2 dT^2 + X3 dT^3, dT = T - TREF [degC], raw_si in m/s^2 / rad/s.\n"
      << "# SCL holds the scale at TREF: set CAL_ACC/GYRO scales to 1 when loading these.\n"
      << "# Load with QGroundControl: Parameters > Tools > Load from file.\n"
      << "#\n"
      << "# Vehicle-Id\tComponent-Id\tName\tValue\tType\n";
  for (const Param& p : params)
    out << "1\t1\t" << p.name << "\t" << p.value << "\t" << p.type << "\n";
  return out.str();
}

std::string FormatPx4(const ThermalModel& model, const ExportOptions& o, ExportSummary* sum) {
  return Px4Text({{o.px4_instance, &model}}, Px4Params(model, o, sum));
}

// INS_TCAL has no device id parameter; the firmware sets INS_ACC<n>_ID and
// INS_GYR<n>_ID itself. The logged ids are named in a comment line (empty
// when unknown), so that the file says which IMU it is for.
std::string ArduPilotIdComment(const ExportOptions& o) {
  const std::array<long long, 2>& id = o.ardupilot_device_id;
  if (id[0] == 0 && id[1] == 0) return "";
  const std::string n = o.ardupilot_instance == 1 ? "" : std::to_string(o.ardupilot_instance);
  return "# For the IMU with INS_ACC" + n + "_ID " + std::to_string(id[0]) + " and INS_GYR" + n +
         "_ID " + std::to_string(id[1]) + " (as logged): check them on the board first.\n";
}

std::string FormatArduPilot(const ThermalModel& model, const ExportOptions& o, ExportSummary* sum) {
  if (o.ardupilot_instance < 1 || o.ardupilot_instance > 3) {
    throw Error(ErrorKind::kUsage, "ArduPilot instance must be 1..3",
                "pass --ardupilot-instance 1..3");
  }
  const std::string pre = "INS_TCAL" + std::to_string(o.ardupilot_instance) + "_";
  const double cal_temp = std::isnan(o.cal_temp_c) ? model.t_ref_c : o.cal_temp_c;
  sum->cal_temp_c = cal_temp;
  std::ostringstream out;
  out << "# ArduPilot temperature calibration (" << pre << "*) for unit " << OneLine(model.unit_id)
      << "\n"
      << "# Generated by `chambercal export --format ardupilot` from a "
      << ModelMethodName(model.method) << " model; ArduPilot subtracts\n"
      << "# P(T - 35) - P(T_cal - 35), P(t) = (c1 t + c2 t^2 + c3 t^3) * 1e-6 [m/s^2, rad/s],\n"
      << "# T_cal = INS_ACC_CALTEMP / INS_GYR_CALTEMP of the firmware's own calibration.\n"
      << ArduPilotIdComment(o) << pre << "ENABLE,1\n"
      << pre << "TMIN," << Fixed(model.t_min_c) << "\n"
      << pre << "TMAX," << Fixed(model.t_max_c) << "\n";
  std::array<std::array<std::array<double, 4>, 3>, 2> shifted;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const double s_drv = DriverScale(model, o, s);
    const auto poly = FirmwareOffsetPolynomial(model, s, s_drv, o.step_c);
    FirmwareOffset off;
    off.origin_c = kArduPilotReferenceC;
    off.relative = true;
    off.cal_temp_c = std::clamp(cal_temp, model.t_min_c, model.t_max_c);
    for (int a = 0; a < 3; ++a) {
      shifted[si][a] = ShiftCubic(poly[a], model.t_ref_c, kArduPilotReferenceC);
      shifted[si][a][0] = 0;  // no constant term: the static calibration holds it
      for (int k = 1; k < 4; ++k) {
        // Stored as float x 1e6; read back the same way.
        shifted[si][a][k] =
            static_cast<float>(shifted[si][a][k] * kArduPilotScale) / kArduPilotScale;
      }
      off.poly[a] = shifted[si][a];
      off.static_offset[a] = model.Evaluate(s, off.cal_temp_c).b[a] / s_drv;
    }
    // ArduPilot calibrates accelerometer offsets and scales but only gyro
    // offsets: its gyro chain keeps the driver's nominal scale.
    const Eigen::Vector3d unit_scale = Eigen::Vector3d::Ones();
    sum->residual[si] = Residual(model, s, o, s_drv, off, off.cal_temp_c,
                                 s == Sensor::kGyro ? &unit_scale : nullptr);
  }
  const char* axis = "XYZ";
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    for (int k = 1; k < 4; ++k) {
      for (int a = 0; a < 3; ++a) {
        out << pre << (s == Sensor::kAccel ? "ACC" : "GYR") << k << "_" << axis[a] << ","
            << Fixed(shifted[si][a][k] * kArduPilotScale) << "\n";
      }
    }
  }
  if (model.t_min_c < -70 || model.t_max_c > 80) {
    sum->warnings.push_back(
        "the model's range exceeds ArduPilot's documented TMIN/TMAX range "
        "-70..80 degC");
  }
  return out.str();
}

// The C header's g-sensitivity table and the function that takes K_g f off
// a raw gyro output (empty without a g-sensitivity).
std::string HeaderGSensitivity(const ThermalModel& model, const std::string& p,
                               const std::string& P) {
  if (!model.g_sensitivity) return "";
  int width = 1;
  for (const ParamPolynomial& g : *model.g_sensitivity) {
    width = std::max(width, static_cast<int>(g.coeffs.size()));
  }
  std::ostringstream out;
  out << "/* Gyroscope g-sensitivity K_g [gyro output units per m/s^2]: the raw gyro output\n"
      << " * carries K_g f, f the specific force [m/s^2, platform frame]. [entry][power], entries\n"
      << " * g_xx g_xy g_xz g_yx g_yy g_yz g_zx g_zy g_zz (row = gyro axis). */\n"
      << "#define " << P << "_G_NUM_COEFFS " << width << "\n"
      << "static const double " << p << "_g_sensitivity_coeffs[9][" << P << "_G_NUM_COEFFS] = {\n";
  for (int i = 0; i < kNumGSensitivity; ++i) {
    const auto& c = (*model.g_sensitivity)[i].coeffs;
    out << "    {";
    for (int k = 0; k < width; ++k) {
      out << (k ? ", " : "")
          << CDouble(k < static_cast<int>(c.size()) ? c[static_cast<size_t>(k)] : 0.0);
    }
    out << "}, /* " << GSensitivityNames()[i] << " */\n";
  }
  out << "};\n\n"
      << "/* Raw gyro output `raw` with K_g(t) f taken off, into `out`: pass `out` to\n"
      << " * " << p << "_correct(" << P
      << "_GYRO, ...). f: the specific force of the same sample,\n"
      << " * i.e. the output of " << p << "_correct(" << P << "_ACCEL, ...) [m/s^2]. temp_c is\n"
      << " * clamped as in " << p << "_correct. */\n"
      << "static inline void " << p
      << "_remove_g_sensitivity(const double raw[3], const double f[3], double temp_c,\n"
      << "                                             double out[3]) {\n"
      << "  double t = temp_c, g[9], dt;\n"
      << "  int i, k;\n"
      << "  if (t < " << P << "_T_MIN_C) t = " << P << "_T_MIN_C;\n"
      << "  if (t > " << P << "_T_MAX_C) t = " << P << "_T_MAX_C;\n"
      << "  dt = t - " << P << "_T_REF_C;\n"
      << "  for (i = 0; i < 9; ++i) {\n"
      << "    g[i] = 0.0;\n"
      << "    for (k = " << P << "_G_NUM_COEFFS - 1; k >= 0; --k) g[i] = g[i] * dt + " << p
      << "_g_sensitivity_coeffs[i][k];\n"
      << "  }\n"
      << "  for (i = 0; i < 3; ++i) out[i] = raw[i] - (g[3 * i] * f[0] + g[3 * i + 1] * f[1] + "
         "g[3 * i + 2] * f[2]);\n"
      << "}\n\n";
  return out.str();
}

std::string FormatHeader(const ThermalModel& model, const ExportOptions& o) {
  if (!IsCIdentifier(o.c_prefix)) {
    throw Error(ErrorKind::kUsage, "'" + o.c_prefix + "' is not a C identifier",
                "pass --c-prefix with letters, digits and '_'");
  }
  const std::string p = o.c_prefix, P = Upper(o.c_prefix);
  int width = 1;
  for (const auto& sensor : model.params) {
    for (const auto& poly : sensor) width = std::max(width, static_cast<int>(poly.coeffs.size()));
  }
  std::ostringstream out;
  out << "/* Temperature model of unit \"" << CComment(model.unit_id) << "\" ("
      << ModelMethodName(model.method) << ", " << ModelBranchName(model.branch)
      << " plateaus), generated by `chambercal export --format header`.\n"
      << " *\n"
      << " * Calibrated value in the platform frame, SI units (m/s^2, rad/s), of a raw output in\n"
      << " * the log's units (accel: " << CComment(model.units[0])
      << ", gyro: " << CComment(model.units[1]) << "):\n"
      << " *   out = T(alpha(t)) * ((raw - b(t)) ./ k(t)),\n"
      << " *   T = [[1, -alpha_yz, alpha_zy], [alpha_xz, 1, -alpha_zx], [-alpha_xy, alpha_yx, "
         "1]],\n"
      << " * every parameter p(t) = sum_k c[k] (t - " << P << "_T_REF_C)^k with t the sensor\n"
      << " * temperature [degC] clamped to [" << P << "_T_MIN_C, " << P << "_T_MAX_C].\n"
      << " * Parameter order: k_x k_y k_z b_x b_y b_z alpha_xy alpha_xz alpha_yx alpha_yz "
         "alpha_zx\n"
      << " * alpha_zy (k in output units per SI unit, b in output units, alpha in rad). */\n"
      << "#ifndef " << P << "_THERMAL_MODEL_H_\n"
      << "#define " << P << "_THERMAL_MODEL_H_\n\n"
      << "#define " << P << "_T_REF_C " << CDouble(model.t_ref_c) << "\n"
      << "#define " << P << "_T_MIN_C " << CDouble(model.t_min_c) << "\n"
      << "#define " << P << "_T_MAX_C " << CDouble(model.t_max_c) << "\n"
      << "#define " << P << "_NUM_COEFFS " << width << "\n\n"
      << "enum { " << P << "_ACCEL = 0, " << P << "_GYRO = 1 };\n\n"
      << "/* [sensor][parameter][power], padded with zeros. */\n"
      << "static const double " << p << "_coeffs[2][12][" << P << "_NUM_COEFFS] = {\n";
  for (Sensor s : kSensors) {
    out << "    { /* " << SensorName(s) << " */\n";
    for (int i = 0; i < kNumParams; ++i) {
      const auto& c = model.params[static_cast<int>(s)][i].coeffs;
      out << "        {";
      for (int k = 0; k < width; ++k) {
        out << (k ? ", " : "")
            << CDouble(k < static_cast<int>(c.size()) ? c[static_cast<size_t>(k)] : 0.0);
      }
      out << "}, /* " << ParamNames()[i] << " */\n";
    }
    out << "    },\n";
  }
  out << "};\n\n"
      << "/* Parameter `param` (0..11) of `sensor` at temperature t [degC], not clamped. */\n"
      << "static inline double " << p << "_param(int sensor, int param, double t) {\n"
      << "  const double* c = " << p << "_coeffs[sensor][param];\n"
      << "  const double dt = t - " << P << "_T_REF_C;\n"
      << "  double v = 0.0;\n"
      << "  int k;\n"
      << "  for (k = " << P << "_NUM_COEFFS - 1; k >= 0; --k) v = v * dt + c[k];\n"
      << "  return v;\n"
      << "}\n\n"
      << "/* Calibrated output `out` (SI) of raw output `raw` of `sensor` at temp_c [degC].\n"
      << " * Returns 1 when temp_c was outside the model's range (clamped), else 0. */\n"
      << "static inline int " << p
      << "_correct(int sensor, const double raw[3], double temp_c, double out[3]) {\n"
      << "  int clamped = 0;\n"
      << "  double t = temp_c, q[12], u0, u1, u2;\n"
      << "  int i;\n"
      << "  if (t < " << P << "_T_MIN_C) {\n"
      << "    t = " << P << "_T_MIN_C;\n"
      << "    clamped = 1;\n"
      << "  } else if (t > " << P << "_T_MAX_C) {\n"
      << "    t = " << P << "_T_MAX_C;\n"
      << "    clamped = 1;\n"
      << "  }\n"
      << "  for (i = 0; i < 12; ++i) q[i] = " << p << "_param(sensor, i, t);\n"
      << "  u0 = (raw[0] - q[3]) / q[0];\n"
      << "  u1 = (raw[1] - q[4]) / q[1];\n"
      << "  u2 = (raw[2] - q[5]) / q[2];\n"
      << "  out[0] = u0 - q[9] * u1 + q[11] * u2;\n"
      << "  out[1] = q[7] * u0 + u1 - q[10] * u2;\n"
      << "  out[2] = -q[6] * u0 + q[8] * u1 + u2;\n"
      << "  return clamped;\n"
      << "}\n\n"
      << HeaderGSensitivity(model, p, P) << "#endif /* " << P << "_THERMAL_MODEL_H_ */\n";
  return out.str();
}

std::string FormatJsonExport(const ThermalModel& model) {
  std::ostringstream out;
  out << "{\n"
      << " \"format\": \"chambercal/export/1\",\n"
      << " \"unit_id\": " << JsonString(model.unit_id) << ",\n"
      << " \"method\": " << JsonString(ModelMethodName(model.method)) << ",\n"
      << " \"branch\": " << JsonString(ModelBranchName(model.branch)) << ",\n"
      << " \"units\": {\"accel\": " << JsonString(model.units[0])
      << ", \"gyro\": " << JsonString(model.units[1]) << "},\n"
      << " \"t_ref_c\": " << FormatDouble(model.t_ref_c) << ",\n"
      << " \"valid_temp_c\": [" << FormatDouble(model.t_min_c) << ", "
      << FormatDouble(model.t_max_c) << "],\n"
      << " \"equation\": \"out = T(alpha) * (raw - b) / k per axis (platform frame, SI); each "
         "parameter p = sum_k coeffs[k] * (temp_c - t_ref_c)^k with temp_c clamped to "
         "valid_temp_c\",\n";
  for (Sensor s : kSensors) {
    out << " " << JsonString(SensorName(s)) << ": {\n";
    for (int i = 0; i < kNumParams; ++i) {
      const auto& c = model.params[static_cast<int>(s)][i].coeffs;
      out << "  " << JsonString(ParamNames()[i]) << ": [";
      for (size_t k = 0; k < c.size(); ++k) out << (k ? ", " : "") << FormatDouble(c[k]);
      out << "]" << (i + 1 < kNumParams ? "," : "") << "\n";
    }
    out << " }" << (s == Sensor::kAccel || model.g_sensitivity ? "," : "") << "\n";
  }
  if (model.g_sensitivity) {
    out << " \"g_sensitivity_equation\": \"gyro: out = T(alpha) * (raw - b - K_g f) / k, K_g = "
           "[[g_xx, g_xy, g_xz], [g_yx, g_yy, g_yz], [g_zx, g_zy, g_zz]] in gyro output units "
           "per m/s^2, f the accel's out of the same sample [m/s^2]; each entry a polynomial "
           "like the parameters\",\n"
        << " \"g_sensitivity\": {\n";
    for (int i = 0; i < kNumGSensitivity; ++i) {
      const auto& c = (*model.g_sensitivity)[i].coeffs;
      out << "  " << JsonString(GSensitivityNames()[i]) << ": [";
      for (size_t k = 0; k < c.size(); ++k) out << (k ? ", " : "") << FormatDouble(c[k]);
      out << "]" << (i + 1 < kNumGSensitivity ? "," : "") << "\n";
    }
    out << " }\n";
  }
  out << "}\n";
  return out.str();
}

void CheckFinite(const ThermalModel& model) {
  for (const auto& sensor : model.params) {
    for (const auto& p : sensor) {
      for (double c : p.coeffs) {
        if (!std::isfinite(c)) {
          throw Error(ErrorKind::kInput, "the model has a non-finite coefficient",
                      "regenerate it with `chambercal thermal`");
        }
      }
    }
  }
  if (!(model.t_max_c >= model.t_min_c)) {
    throw Error(ErrorKind::kInput, "the model has no valid temperature range",
                "regenerate it with `chambercal thermal`");
  }
}

}  // namespace

const char* ExportFormatName(ExportFormat f) {
  switch (f) {
    case ExportFormat::kPx4:
      return "px4";
    case ExportFormat::kArduPilot:
      return "ardupilot";
    case ExportFormat::kHeader:
      return "header";
    case ExportFormat::kJson:
      return "json";
  }
  return "json";
}

bool ParseExportFormat(const std::string& name, ExportFormat* f) {
  for (ExportFormat c :
       {ExportFormat::kPx4, ExportFormat::kArduPilot, ExportFormat::kHeader, ExportFormat::kJson}) {
    if (name == ExportFormatName(c)) {
      *f = c;
      return true;
    }
  }
  return false;
}

std::string ExportSummary::BriefReport() const {
  std::ostringstream s;
  s << "export (" << ExportFormatName(format) << ")";
  if (has_residual) {
    char line[400];
    for (Sensor sensor : kSensors) {
      const ExportResidual& r = residual[static_cast<int>(sensor)];
      const bool accel = sensor == Sensor::kAccel;
      // mg for the accelerometer (standard gravity), deg/s for the gyroscope.
      const double f = accel ? 1000.0 / kStandardGravity : kDegPerRad;
      const char* unit = accel ? "mg" : "deg/s";
      std::snprintf(line, sizeof(line),
                    "\n  %s max error vs the full model over the range (x y z, %s): offset "
                    "polynomial %.3g %.3g %.3g; + scale/misalignment drift frozen at %.1f degC "
                    "%.3g %.3g %.3g (worst at %.1f degC); firmware chain (diagonal scale, no "
                    "misalignment) %.3g %.3g %.3g",
                    SensorName(sensor), unit, f * r.offset_si[0], f * r.offset_si[1],
                    f * r.offset_si[2], cal_temp_c, f * r.drift_si[0], f * r.drift_si[1],
                    f * r.drift_si[2], r.drift_worst_temp_c, f * r.firmware_si[0],
                    f * r.firmware_si[1], f * r.firmware_si[2]);
      s << line;
    }
  }
  for (const auto& w : warnings) s << "\n  warning: " << w;
  return s.str();
}

std::array<double, 4> ShiftCubic(const std::array<double, 4>& c, double from_c, double to_c) {
  // p(x) with x = T - from = y + d, y = T - to, d = to - from.
  const double d = to_c - from_c;
  static constexpr double kBinom[4][4] = {{1, 0, 0, 0}, {1, 1, 0, 0}, {1, 2, 1, 0}, {1, 3, 3, 1}};
  std::array<double, 4> out{0, 0, 0, 0};
  for (int m = 0; m < 4; ++m) {
    for (int k = m; k < 4; ++k)
      out[static_cast<size_t>(m)] += c[static_cast<size_t>(k)] * kBinom[k][m] * std::pow(d, k - m);
  }
  return out;
}

std::array<std::array<double, 4>, 3> FirmwareOffsetPolynomial(const ThermalModel& model,
                                                              Sensor sensor, double counts_per_si,
                                                              double step_c) {
  std::array<std::array<double, 4>, 3> out{};
  const int si = static_cast<int>(sensor);
  for (int a = 0; a < 3; ++a) {
    const ParamPolynomial& b = model.params[si][kBx + a];
    if (b.coeffs.size() <= 4) {
      for (size_t k = 0; k < b.coeffs.size(); ++k) out[a][k] = b.coeffs[k] / counts_per_si;
      continue;
    }
    // Least-squares cubic on the range grid (columns scaled by the span).
    const std::vector<double> t = Grid(model, step_c);
    double span = 1;
    for (double v : t) span = std::max(span, std::abs(v - model.t_ref_c));
    Eigen::MatrixXd v(static_cast<Eigen::Index>(t.size()), 4);
    Eigen::VectorXd y(static_cast<Eigen::Index>(t.size()));
    for (size_t i = 0; i < t.size(); ++i) {
      const double x = (t[i] - model.t_ref_c) / span;
      for (int k = 0; k < 4; ++k) v(static_cast<Eigen::Index>(i), k) = std::pow(x, k);
      y[static_cast<Eigen::Index>(i)] = b.Evaluate(t[i] - model.t_ref_c) / counts_per_si;
    }
    const Eigen::Vector4d c = v.colPivHouseholderQr().solve(y);
    for (int k = 0; k < 4; ++k) out[a][k] = c[k] / std::pow(span, k);
  }
  return out;
}

std::string FormatExport(const ThermalModel& model, const ExportOptions& options,
                         ExportSummary* summary) {
  ExportSummary local;
  ExportSummary& sum = summary ? *summary : local;
  sum = ExportSummary{};
  sum.format = options.format;
  if (!(options.step_c > 0)) throw Error(ErrorKind::kUsage, "step_c must be > 0");
  CheckFinite(model);
  // The firmware formats hold a cubic offset: say which offsets are beyond
  // it (their error is the "offset polynomial" figure of the summary).
  auto beyond_cubic = [&] {
    for (Sensor s : kSensors) {
      for (int a = 0; a < 3; ++a) {
        const ParamPolynomial& b = model.params[static_cast<int>(s)][kBx + a];
        if (b.coeffs.size() <= 4) continue;
        sum.warnings.push_back(std::string(SensorName(s)) + " " + ParamNames()[kBx + a] +
                               " is of order " + std::to_string(b.coeffs.size() - 1) +
                               ": the format carries its least-squares cubic (offset polynomial "
                               "error above); a model with --max-order 3 exports exactly");
      }
    }
  };
  if (model.g_sensitivity &&
      (options.format == ExportFormat::kPx4 || options.format == ExportFormat::kArduPilot)) {
    sum.warnings.push_back(
        "the format cannot carry the gyroscope's g-sensitivity K_g: the gyro errors above "
        "include it (each rate also at +-g on each axis)");
  }
  switch (options.format) {
    case ExportFormat::kPx4: {
      sum.has_residual = true;
      std::string text = FormatPx4(model, options, &sum);
      beyond_cubic();
      return text;
    }
    case ExportFormat::kArduPilot: {
      sum.has_residual = true;
      std::string text = FormatArduPilot(model, options, &sum);
      beyond_cubic();
      return text;
    }
    case ExportFormat::kHeader:
      return FormatHeader(model, options);
    case ExportFormat::kJson:
      return FormatJsonExport(model);
  }
  throw Error(ErrorKind::kInternal, "unknown export format");
}

void WriteExport(const ThermalModel& model, const ExportOptions& options, const std::string& path,
                 ExportSummary* summary) {
  WriteFileAtomic(path, FormatExport(model, options, summary));
}

std::string FormatPx4Instances(const std::vector<ThermalModel>& models,
                               const std::vector<ExportOptions>& options,
                               std::vector<ExportSummary>* summaries) {
  if (models.empty() || models.size() > 3 || options.size() != models.size()) {
    throw Error(ErrorKind::kUsage,
                "PX4 holds 1 to 3 instances, got " + std::to_string(models.size()) + " models",
                "pass at most three model.json");
  }
  summaries->assign(models.size(), ExportSummary{});
  std::vector<std::pair<int, const ThermalModel*>> instances;
  std::vector<Param> params;
  for (size_t n = 0; n < models.size(); ++n) {
    ExportOptions o = options[n];
    o.format = ExportFormat::kPx4;
    o.px4_instance = static_cast<int>(n);
    FormatExport(models[n], o, &(*summaries)[n]);  // checks, residuals and warnings
    ExportSummary again;
    for (Param& p : Px4Params(models[n], o, &again)) params.push_back(std::move(p));
    instances.emplace_back(o.px4_instance, &models[n]);
  }
  return Px4Text(instances, std::move(params));
}

}  // namespace chambercal
