// The nonlinearity check (fit/nonlinearity.h) through the command line: a
// quadratic accelerometer and gyroscope (simulate --*-quadratic-scale) are
// significant in fit.json and the fit summary, and the datasheet carries the
// nonlinearity row, failing the unit when a limit is below it; a linear unit
// is not significant.
//
// Every sweep is one plateau at 25 degC of the default 27-pose plan (100
// deg/s spins), 100 Hz, 4 s holds (400 samples a pose), all poses training.
// The simulator's output is u + q u^2 / FS + b + noise (u = M s, FS the
// register's limit: 4095 counts for the ADXL345, 32767 for the ITG-3200), so
// the check's c_a = q_a / FS_a.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/artifacts.h"
#include "tests/hardening_util.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

constexpr double kAccelFs = 4095, kGyroFs = 32767;

// The datasheet's table row (<tr> ... </tr>) that holds `text`; empty when
// none does.
std::string RowWith(const std::string& html, const std::string& text) {
  const size_t at = html.find(text);
  if (at == std::string::npos) return "";
  const size_t begin = html.rfind("<tr", at);
  const size_t end = html.find("</tr>", at);
  if (begin == std::string::npos || end == std::string::npos) return "";
  return html.substr(begin, end - begin);
}

// The one-plateau sweep with `effect` (OnePlateauSweep) in `tmp`; returns
// fit.json and sets *fit_err to the fit's summary.
FitArtifact SimulateAndFit(const TempDir& tmp, const std::string& effect,
                           const std::string& fit_flags, std::string* fit_err) {
  const CommandResult r = testing::OnePlateauSweep(tmp.path().string(), 9, effect, fit_flags);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  *fit_err = r.err;
  return ReadFit(tmp.File("fit.json"));
}

const SensorFit& Of(const FitArtifact& fit, Sensor s) {
  return fit.plateaus.at(0).sensor[static_cast<int>(s)];
}

// A linear unit: both sensors' checks ran and are not significant (false
// alarm 1e-6 per sensor, fit/nonlinearity.h); --no-nonlinearity-check
// leaves the field out of fit.json.
TEST(NonlinearityCli, LinearUnitIsNotSignificant) {
  TempDir tmp;
  std::string err;
  const FitArtifact fit = SimulateAndFit(tmp, "", "", &err);
  for (Sensor s : kSensors) {
    ASSERT_TRUE(Of(fit, s).nonlinearity.has_value()) << SensorName(s);
    EXPECT_FALSE(Of(fit, s).nonlinearity->AnySignificant()) << SensorName(s);
  }
  EXPECT_EQ(err.find("nonlinearity"), std::string::npos) << err;
  const std::string d = tmp.path().string();
  const CommandResult off = RunChambercal("fit " + d + "/plateaus.json --no-nonlinearity-check -o " +
                                          d + "/off.json");
  ASSERT_EQ(off.exit_code, 0) << off.err;
  const FitArtifact without = ReadFit(tmp.File("off.json"));
  for (Sensor s : kSensors) EXPECT_FALSE(Of(without, s).nonlinearity.has_value());
  EXPECT_EQ(testing::Slurp(d + "/off.json").find("nonlinearity"), std::string::npos);
}

// q = 5 % FS on the accelerometer (c = 1.2e-5 / count: 0.8 counts at 1 g,
// 0.08 % of the +-1 g range) and 10 % FS on the gyroscope (c = 3.1e-6 /
// count: 6.3 counts at 100 deg/s, 0.11 % of the +-100 deg/s range). Per
// axis the poses give sigma_c = (pose-mean noise) / (u_1^2 sqrt(sum_i (v_i -
// mean v)^2)) with v_i = u_i^2 / u_1^2: accelerometer 0.039 counts, u_1 =
// 256, sum 3.1 -> 3.4e-7 (z 36); gyroscope 0.22 counts, u_1 = 1438, sum 2.4
// -> 6.7e-8 (z 45). The test checks |c| / sigma > 11 on the fit's own sigma
// (a property of the sweep, not of the draw), so each axis is significant
// unless its error exceeds 11 x 0.98 - 5.1 > 5.3 sigma (6 axes x 6e-8), and
// each c is within 5.3 sigma plus the one-step allowance of 2 % of c
// (fit/nonlinearity_test.cc) of q / FS (6 x 1.2e-7). The linear model is
// then inconsistent (its chi-square grows by about z^2), so thermal needs
// --accept-inconsistent; the datasheet shows the row, PASS against the
// default 0.5 % and FAIL against a limit of 0.05 % (the accelerometer's 0.08
// % is 0.0022 % sigma, so 13 sigma above it).
TEST(NonlinearityCli, QuadraticUnitIsSignificantAndOnTheDatasheet) {
  TempDir tmp;
  std::string err;
  const FitArtifact fit = SimulateAndFit(
      tmp, "--accel-quadratic-scale 0.05 --gyro-quadratic-scale 0.1", "", &err);
  const double truth[2] = {0.05 / kAccelFs, 0.1 / kGyroFs};
  for (Sensor s : kSensors) {
    SCOPED_TRACE(SensorName(s));
    ASSERT_TRUE(Of(fit, s).nonlinearity.has_value());
    const double c = truth[static_cast<int>(s)];
    for (const AxisNonlinearity& a : Of(fit, s).nonlinearity->axis) {
      ASSERT_GT(c / a.quadratic_std, 11);
      EXPECT_TRUE(a.significant) << a.z;
      EXPECT_LT(std::abs(a.quadratic - c), 5.3 * a.quadratic_std + 0.02 * c);
    }
  }
  EXPECT_NE(err.find("accel: significant nonlinearity"), std::string::npos) << err;
  EXPECT_NE(err.find("gyro: significant nonlinearity"), std::string::npos) << err;

  const std::string d = tmp.path().string();
  const CommandResult thermal = RunChambercal(
      "thermal " + d + "/fit.json --constant --accept-inconsistent -o " + d + "/model.json");
  ASSERT_EQ(thermal.exit_code, 0) << thermal.err;
  const std::string inputs = " --plateaus " + d + "/plateaus.json --fit " + d + "/fit.json --model " +
                             d + "/model.json";
  const CommandResult report = RunChambercal("report --no-pdf" + inputs + " -o " + d + "/report");
  ASSERT_EQ(report.exit_code, 0) << report.err;
  const std::string kRow = "nonlinearity (second-order scale";
  const std::string html = testing::Slurp(d + "/report/index.html");
  const std::string row = RowWith(html, kRow);
  EXPECT_NE(row.find("PASS"), std::string::npos) << row;
  EXPECT_NE(html.find(kRow, html.find(kRow) + 1), std::string::npos) << "one row per sensor";

  testing::WriteText(d + "/limits.json",
                     R"({"format": "chambercal/limits/1", "accel": {"nonlinearity_max_pct": 0.05}})");
  const CommandResult strict = RunChambercal("report --no-pdf" + inputs + " --limits " + d +
                                             "/limits.json -o " + d + "/strict");
  ASSERT_EQ(strict.exit_code, 0) << strict.err;
  const std::string strict_row = RowWith(testing::Slurp(d + "/strict/index.html"), kRow);
  EXPECT_NE(strict_row.find("FAIL"), std::string::npos) << strict_row;
  EXPECT_NE(strict_row.find("accel"), std::string::npos) << strict_row;
}

}  // namespace
}  // namespace chambercal
