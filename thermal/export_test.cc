#include "thermal/export.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "core/error.h"
#include "core/text_util.h"
#include "tests/temp_dir.h"
#include "thermal/compensator.h"
#include "thermal/thermal_fit.h"
#include "thermal/thermal_test_util.h"

namespace chambercal {
namespace {

constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;
// The ADXL345 / ITG-3200 driver scales: 256 LSB/g, 14.375 LSB/(deg/s).
const std::array<double, 2> kDriver = {256.0 / kStandardGravity, 14.375 * kDegPerRad};

// A two-stage model of a simulated unit (orders up to cubic).
const ThermalModel& SimModel() {
  static const ThermalModel m = [] {
    const auto sweep = testing::SimulateSweep(3, 21, testing::TenPlateaus(), 200);
    return FitThermalModel(ThermalOptions{}, testing::FitSweep(sweep.plateaus), nullptr);
  }();
  return m;
}

std::vector<double> Grid(const ThermalModel& m) {
  std::vector<double> t;
  for (double v = m.t_min_c; v <= m.t_max_c + 1e-9; v += 0.5) t.push_back(v);
  return t;
}

// The model's offset in the driver's SI units, b(T) / s_drv.
double ModelOffset(const ThermalModel& m, Sensor s, int axis, double t) {
  return m.Evaluate(s, t).b[axis] / kDriver[static_cast<int>(s)];
}

std::map<std::string, std::string> ParsePx4(const std::string& text) {
  std::map<std::string, std::string> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto f = SplitFields(line, '\t');
    EXPECT_EQ(f.size(), 5u) << line;
    EXPECT_EQ(f[0], "1");
    EXPECT_EQ(f[1], "1");
    out[std::string(f[2])] = std::string(f[3]);
  }
  return out;
}

float AsFloat(const std::map<std::string, std::string>& p, const std::string& name) {
  const auto it = p.find(name);
  EXPECT_NE(it, p.end()) << name;
  if (it == p.end()) return 0;
  double v;
  EXPECT_TRUE(ParseDouble(it->second, &v)) << it->second;
  return static_cast<float>(v);
}

// PX4's calc_thermal_offsets_3D in float.
float Px4Offset(const std::map<std::string, std::string>& p, const std::string& pre, int axis,
                float temp) {
  const float tmin = AsFloat(p, pre + "TMIN"), tmax = AsFloat(p, pre + "TMAX");
  const float tref = AsFloat(p, pre + "TREF");
  const float dt = std::min(std::max(temp, tmin), tmax) - tref;
  const std::string a = "_" + std::to_string(axis);
  return AsFloat(p, pre + "X0" + a) + AsFloat(p, pre + "X1" + a) * dt +
         AsFloat(p, pre + "X2" + a) * dt * dt + AsFloat(p, pre + "X3" + a) * dt * dt * dt;
}

// The offset range of a sensor axis over the model's range.
double OffsetRange(const ThermalModel& m, Sensor s, int axis) {
  double lo = 1e300, hi = -1e300;
  for (double t : Grid(m)) {
    lo = std::min(lo, ModelOffset(m, s, axis, t));
    hi = std::max(hi, ModelOffset(m, s, axis, t));
  }
  return hi - lo;
}

TEST(Export, Px4ReproducesTheOffsetCorrection) {
  const ThermalModel& m = SimModel();
  ExportOptions o;
  o.format = ExportFormat::kPx4;
  o.counts_per_si = kDriver;
  o.px4_device_id = {1442826, 2494218};
  ExportSummary summary;
  const auto p = ParsePx4(FormatExport(m, o, &summary));
  EXPECT_EQ(p.at("TC_A_ENABLE"), "1");
  EXPECT_EQ(p.at("TC_G_ENABLE"), "1");
  EXPECT_EQ(p.at("TC_A0_ID"), "1442826");
  EXPECT_EQ(p.at("TC_G0_ID"), "2494218");
  for (Sensor s : kSensors) {
    const std::string pre = s == Sensor::kAccel ? "TC_A0_" : "TC_G0_";
    for (int a = 0; a < 3; ++a) {
      // 1 % of the offset's range over the tested temperatures.
      const double tol = 0.01 * OffsetRange(m, s, a);
      double worst = 0;
      for (double t : Grid(m)) {
        worst = std::max(
            worst, std::abs(Px4Offset(p, pre, a, static_cast<float>(t)) - ModelOffset(m, s, a, t)));
      }
      EXPECT_LT(worst, tol) << pre << a;
      // SCL is the scale at TREF: s_drv / k(TREF).
      EXPECT_NEAR(AsFloat(p, pre + "SCL_" + std::to_string(a)),
                  kDriver[static_cast<int>(s)] / m.Evaluate(s, m.t_ref_c).k[a], 1e-6);
    }
  }
  EXPECT_TRUE(summary.has_residual);
  // A cubic offset polynomial is carried exactly (float rounding only:
  // 1e-7 relative of offsets of at most ~0.5 m/s^2 / ~0.1 rad/s). The
  // gyro's g-sensitivity, which the format cannot carry and the residual
  // includes (GSensitivityExport), is left out for this.
  ThermalModel without_kg = m;
  without_kg.g_sensitivity.reset();
  FormatExport(without_kg, o, &summary);
  EXPECT_LT(summary.residual[0].offset_si.maxCoeff(), 1e-6);
  EXPECT_LT(summary.residual[1].offset_si.maxCoeff(), 1e-6);
}

TEST(Export, ArduPilotReproducesTheOffsetCorrection) {
  const ThermalModel& m = SimModel();
  ExportOptions o;
  o.format = ExportFormat::kArduPilot;
  o.counts_per_si = kDriver;
  ExportSummary summary;
  const std::string text = FormatExport(m, o, &summary);
  std::map<std::string, double> p;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto f = SplitFields(line, ',');
    ASSERT_EQ(f.size(), 2u) << line;
    double v;
    ASSERT_TRUE(ParseDouble(f[1], &v)) << line;
    p[std::string(f[0])] = static_cast<float>(v);
  }
  EXPECT_EQ(p.size(), 21u);  // ENABLE, TMIN, TMAX, 3 x 3 ACC, 3 x 3 GYR
  EXPECT_EQ(p.at("INS_TCAL1_ENABLE"), 1);
  const float tmin = static_cast<float>(p.at("INS_TCAL1_TMIN"));
  const float tmax = static_cast<float>(p.at("INS_TCAL1_TMAX"));
  // AP_InertialSensor_TCal::correct_sensor in float: v -= P(T - 35) - P(Tcal - 35).
  auto poly = [&](const std::string& what, int axis, float t) {
    const char* xyz[] = {"X", "Y", "Z"};
    const float c1 = static_cast<float>(p.at("INS_TCAL1_" + what + "1_" + xyz[axis]));
    const float c2 = static_cast<float>(p.at("INS_TCAL1_" + what + "2_" + xyz[axis]));
    const float c3 = static_cast<float>(p.at("INS_TCAL1_" + what + "3_" + xyz[axis]));
    const float td = std::min(std::max(t, tmin), tmax) - 35.0f;
    return (c1 + (c2 + c3 * td) * td) * td * 1.0e-6f;
  };
  const float tcal = 20.0f;  // the firmware's own calibration temperature
  for (Sensor s : kSensors) {
    const std::string what = s == Sensor::kAccel ? "ACC" : "GYR";
    for (int a = 0; a < 3; ++a) {
      const double tol = 0.01 * OffsetRange(m, s, a);
      double worst = 0;
      for (double t : Grid(m)) {
        const double fw = poly(what, a, static_cast<float>(t)) - poly(what, a, tcal);
        const double want = ModelOffset(m, s, a, t) - ModelOffset(m, s, a, tcal);
        worst = std::max(worst, std::abs(fw - want));
      }
      EXPECT_LT(worst, tol) << what << a;
    }
  }
}

// What the firmware formats cannot express, checked on a model whose only
// temperature dependence besides the bias is a linear k_x drift of
// 1e-4 / degC: frozen at t_ref the drift leaves g |k(T)/k(t_ref) - 1| on the
// x input.
TEST(Export, ReportsTheErrorOfWhatTheFormatCannotExpress) {
  ThermalModel m;
  m.unit_id = "drift";
  m.t_ref_c = 25;
  m.t_min_c = -40;
  m.t_max_c = 85;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& p = m.params[s][i];
      p.order = i >= kBx && i <= kBz ? 3 : 0;
      p.coeffs.assign(static_cast<size_t>(p.order + 1), 0.0);
      p.coeffs[0] = i < 3 ? kDriver[s] : 0.0;
      if (i >= kBx && i <= kBz) p.coeffs = {2.0, 0.05, -1e-3, 2e-5};
      p.covariance = Eigen::MatrixXd::Zero(p.order + 1, p.order + 1);
    }
  }
  m.params[0][kKx].order = 1;
  m.params[0][kKx].coeffs = {kDriver[0], 1e-4 * kDriver[0]};
  m.params[0][kKx].covariance = Eigen::Matrix2d::Zero();
  for (ExportFormat f : {ExportFormat::kPx4, ExportFormat::kArduPilot}) {
    ExportOptions o;
    o.format = f;
    o.counts_per_si = kDriver;
    ExportSummary s;
    FormatExport(m, o, &s);
    const double mg = 1000.0 / kStandardGravity;
    // Offset polynomial carried (float): below 1e-4 mg.
    EXPECT_LT(s.residual[0].offset_si.maxCoeff() * mg, 1e-4) << ExportFormatName(f);
    // k_x drift: calibrated x = k(T)/k(25) g = (1 + 1e-4 (T - 25)) g, worst
    // at -40 degC: 65e-4 g (6.5 mg; 6 mg at 85 degC).
    const double expected = kStandardGravity * 65e-4;
    EXPECT_NEAR(s.residual[0].drift_si[0], expected, 1e-6 * expected) << ExportFormatName(f);
    EXPECT_DOUBLE_EQ(s.residual[0].drift_worst_temp_c, -40);
    EXPECT_LT(s.residual[0].drift_si[1] * mg, 1e-4);
    EXPECT_LT(s.residual[1].drift_si.maxCoeff(), 1e-9);
    EXPECT_NE(s.BriefReport().find("mg"), std::string::npos);
  }
}

// A quintic offset (a model made with --max-order 5) is beyond the
// firmware's cubic: the export carries its least-squares cubic, and the
// printed offset residual is exactly the largest difference between what
// PX4 then removes (its own float arithmetic, parsed back from the file) and
// the model's offset on the 0.5 degC grid. With K = s_drv and no
// misalignment that difference is the input error itself.
TEST(Export, PrintsTheOffsetErrorOfAPolynomialBeyondCubic) {
  ThermalModel m;
  m.unit_id = "quintic";
  m.t_ref_c = 25;
  m.t_min_c = -40;
  m.t_max_c = 85;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& p = m.params[s][i];
      p.order = 0;
      p.coeffs = {i < 3 ? kDriver[s] : 0.0};
      if (i >= kBx && i <= kBz) {
        p.order = 3;
        p.coeffs = {2.0, 0.05, -1e-3, 2e-5};
      }
      p.covariance = Eigen::MatrixXd::Zero(p.order + 1, p.order + 1);
    }
  }
  // 1e-6 dT^4 + 1e-8 dT^5 counts: 18 and 12 counts at dT = -65 degC.
  m.params[0][kBx].order = 5;
  m.params[0][kBx].coeffs = {2.0, 0.05, -1e-3, 2e-5, 1e-6, 1e-8};
  m.params[0][kBx].covariance = Eigen::MatrixXd::Zero(6, 6);
  ExportOptions o;
  o.format = ExportFormat::kPx4;
  o.counts_per_si = kDriver;
  ExportSummary summary;
  const auto p = ParsePx4(FormatExport(m, o, &summary));
  double worst = 0;
  for (double t : Grid(m)) {
    worst = std::max(worst, std::abs(Px4Offset(p, "TC_A0_", 0, static_cast<float>(t)) -
                                     ModelOffset(m, Sensor::kAccel, 0, t)));
  }
  // The cubic cannot follow the quintic: far above float rounding (the
  // quartic and quintic terms reach ~1 m/s^2 at the ends; the cubic leaves
  // 0.16 m/s^2, 13 % of the offset's range, so the 1 % of the firmware
  // formats holds for models up to cubic only, and the summary warns).
  EXPECT_GT(worst, 1e-3);
  // Reported: the same number up to float rounding of the printed
  // coefficients (1e-7 relative of offsets below ~2 m/s^2, computed in double
  // by the export and in float here).
  EXPECT_NEAR(summary.residual[0].offset_si[0], worst, 1e-5);
  // The cubic axes are carried exactly.
  EXPECT_LT(summary.residual[0].offset_si[1], 1e-6);
  char want[32];
  std::snprintf(want, sizeof(want), "%.3g",
                1000.0 / kStandardGravity * summary.residual[0].offset_si[0]);
  EXPECT_NE(summary.BriefReport().find(want), std::string::npos) << summary.BriefReport();
  EXPECT_NE(summary.BriefReport().find("accel b_x is of order 5"), std::string::npos)
      << summary.BriefReport();
}

TEST(Export, ShiftCubicIsExact) {
  const std::array<double, 4> c = {1.5, -0.2, 3e-3, -4e-5};
  const std::array<double, 4> d = ShiftCubic(c, 25, 35);
  for (double t : {-40.0, 0.0, 35.0, 85.0}) {
    const double x = t - 25, y = t - 35;
    EXPECT_NEAR(c[0] + x * (c[1] + x * (c[2] + x * c[3])),
                d[0] + y * (d[1] + y * (d[2] + y * d[3])), 1e-12);
  }
}

TEST(Export, CountModelNeedsTheDriverScale) {
  ExportOptions o;
  o.format = ExportFormat::kPx4;
  try {
    FormatExport(SimModel(), o, nullptr);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kUsage);
    EXPECT_NE(e.hint().find("--accel-counts-per-si"), std::string::npos);
  }
  o.format = ExportFormat::kHeader;
  o.c_prefix = "1bad";
  EXPECT_THROW(FormatExport(SimModel(), o, nullptr), Error);
}

// Text from the model lands in comments of the generated files. A unit id
// with a line break, "*/" or "/*" must stay inside them: no parameter line
// of its own in the PX4 and ArduPilot files, no code in the header.
TEST(Export, ModelTextStaysInsideComments) {
  ThermalModel m = SimModel();
  m.unit_id = "u1 */ int injected; /* x\nTC_A0_ID\t1\rINS_TCAL1_ENABLE,0";
  m.units[0] += "*/";
  ExportOptions o;
  o.counts_per_si = kDriver;
  o.px4_device_id = {1442826, 2494218};
  for (ExportFormat f : {ExportFormat::kPx4, ExportFormat::kArduPilot}) {
    o.format = f;
    std::istringstream in(FormatExport(m, o, nullptr));
    std::string line;
    while (std::getline(in, line)) {
      EXPECT_TRUE(line.empty() || line[0] == '#' || line.rfind("1\t1\t", 0) == 0 ||
                  line.rfind("INS_TCAL1_", 0) == 0)
          << line;
      EXPECT_NE(line, "INS_TCAL1_ENABLE,0");
    }
  }
  o.format = ExportFormat::kHeader;
  const std::string h = FormatExport(m, o, nullptr);
  const size_t first_end = h.find("*/");
  ASSERT_NE(first_end, std::string::npos);
  EXPECT_GT(first_end, h.find("int injected; / * x TC_A0_ID 1 INS_TCAL1_ENABLE,0")) << h;
  EXPECT_GT(first_end, h.find("counts* /")) << h;
  const std::string comment = h.substr(0, first_end);
  EXPECT_EQ(comment.find("/*", 2), std::string::npos) << comment;
}

TEST(Export, JsonCarriesEveryCoefficient) {
  ExportOptions o;
  o.format = ExportFormat::kJson;
  const ThermalModel& m = SimModel();
  const auto j = nlohmann::json::parse(FormatExport(m, o, nullptr));
  EXPECT_EQ(j.at("format"), "chambercal/export/1");
  EXPECT_EQ(j.at("t_ref_c").get<double>(), m.t_ref_c);
  for (Sensor s : kSensors) {
    for (int i = 0; i < kNumParams; ++i) {
      EXPECT_EQ(j.at(SensorName(s)).at(ParamNames()[i]).get<std::vector<double>>(),
                m.params[static_cast<int>(s)][i].coeffs);
    }
  }
}

// The generated header compiles as C99 and its function gives what
// Compensator gives (to double round-off), clamping included.
TEST(Export, HeaderCompilesAndMatchesTheCompensator) {
  if (std::system("command -v cc > /dev/null 2>&1") != 0) GTEST_SKIP() << "no C compiler";
  const ThermalModel& m = SimModel();
  ExportOptions o;
  o.format = ExportFormat::kHeader;
  o.c_prefix = "unit3";
  const testing::TempDir tmp;
  const std::filesystem::path dir = tmp.path();
  std::ofstream(dir / "model.h") << FormatExport(m, o, nullptr);
  std::ofstream(dir / "main.c") << R"(#include <stdio.h>
#include "model.h"
int main(void) {
  const double raw[3] = {12.0, -250.0, 30.0};
  const double temps[4] = {-60.0, -12.5, 33.0, 95.0};
  int s, t;
  for (s = 0; s < 2; ++s) {
    for (t = 0; t < 4; ++t) {
      double out[3];
      const int c = unit3_correct(s, raw, temps[t], out);
      printf("%d %.17g %.17g %.17g\n", c, out[0], out[1], out[2]);
    }
  }
  return 0;
}
)";
  const std::string bin = (dir / "main").string();
  const std::string cmd = "cc -std=c99 -Wall -Wextra -Werror -pedantic -o " + bin + " " +
                          (dir / "main.c").string() + " && " + bin + " > " +
                          (dir / "out.txt").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream in(dir / "out.txt");
  const Compensator comp(m);
  for (Sensor s : kSensors) {
    for (double t : {-60.0, -12.5, 33.0, 95.0}) {
      int c;
      Eigen::Vector3d got;
      in >> c >> got[0] >> got[1] >> got[2];
      bool clamped;
      const Eigen::Vector3d want = comp.Apply(s, Eigen::Vector3d(12, -250, 30), t, &clamped);
      EXPECT_EQ(c != 0, clamped);
      EXPECT_LT((got - want).norm(), 1e-12 * want.norm() + 1e-15) << SensorName(s) << " " << t;
    }
  }
}

}  // namespace
}  // namespace chambercal
