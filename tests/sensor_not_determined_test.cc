// One sensor not determined by a sweep, through the command line: a plan of
// static faces only (no rate-table spin) determines the accelerometer but
// not the gyroscope at every plateau. fit writes the gyroscope
// not_determined; thermal models the accelerometer and marks the gyroscope
// not_determined in model.json (exit 0; exit 5 with --strict); apply passes
// the gyroscope's raw values through, marked uncalibrated; export, report,
// fleet and db add refuse the model with a clear error (exit 3).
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

// 6 faces and their 12 edge-diagonal neighbours at 45 degrees: static
// poses only, so every gyroscope rate is zero.
std::string StaticPlan() {
  std::string s = "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n";
  const char* faces[] = {"1,0,0", "-1,0,0", "0,1,0", "0,-1,0", "0,0,1", "0,0,-1"};
  for (int i = 0; i < 6; ++i) s += std::to_string(i) + "," + faces[i] + ",0,0,0\n";
  const double h = std::sqrt(0.5);
  int id = 6;
  for (int a = 0; a < 3; ++a) {
    for (int b = a + 1; b < 3; ++b) {
      for (double sa : {h, -h}) {
        for (double sb : {h, -h}) {
          double up[3] = {0, 0, 0};
          up[a] = sa;
          up[b] = sb;
          s += std::to_string(id++) + "," + std::to_string(up[0]) + "," + std::to_string(up[1]) +
               "," + std::to_string(up[2]) + ",0,0,0\n";
        }
      }
    }
  }
  return s;
}

// simulate (two plateaus 20 degC apart, the static plan) -> ingest -> fit
// -> thermal, made once per binary.
const std::string& Fixture() {
  static const std::string dir = [] {
    const std::string plan_dir = ::testing::TempDir() + "/chambercal-static-plan";
    std::filesystem::create_directories(plan_dir);
    testing::WriteText(plan_dir + "/plan.csv", StaticPlan());
    std::string error;
    const std::string d = testing::SharedFixture(
        "static-plan",
        {"simulate --seed 11 --plateaus=15,35 --settle-c-per-min 0.005 --noise-interval-s 20 "
         "--plan " +
             plan_dir + "/plan.csv -o {dir}/sim",
         "ingest {dir}/sim/log.csv --plan {dir}/sim/plan.csv -o {dir}/plateaus.json",
         "fit {dir}/plateaus.json -o {dir}/fit.json", "thermal {dir}/fit.json -o {dir}/model.json"},
        &error);
    EXPECT_FALSE(d.empty()) << error;
    return d;
  }();
  return dir;
}

TEST(SensorNotDetermined, ThermalModelsTheOtherSensor) {
  const std::string& d = Fixture();
  ASSERT_FALSE(d.empty());
  const FitArtifact fit = ReadFit(d + "/fit.json");
  ASSERT_EQ(fit.plateaus.size(), 2u);
  for (const PlateauFit& p : fit.plateaus) {
    EXPECT_TRUE(p.sensor[0].converged);
    EXPECT_EQ(p.sensor[1].status, kStatusNotDetermined);
  }
  const ThermalModel m = ReadModel(d + "/model.json");
  EXPECT_TRUE(m.Determined(Sensor::kAccel));
  EXPECT_FALSE(m.Determined(Sensor::kGyro));
  EXPECT_NE(m.not_determined_reason[1].find("k_x"), std::string::npos)
      << m.not_determined_reason[1];
  EXPECT_EQ(m.method, ModelMethod::kTwoStage);
  EXPECT_EQ(m.NumCoeffs(Sensor::kGyro), 0);
  // The accelerometer is calibrated: its sensitivity is the ADXL345's
  // (about 256 counts per g) to the part's tolerance.
  const double k = m.Evaluate(Sensor::kAccel, 25).k.x() * 9.80665;
  EXPECT_GT(k, 200);
  EXPECT_LT(k, 300);
  const std::string text = testing::Slurp(d + "/model.json");
  EXPECT_NE(text.find("\"status\": \"not_determined\""), std::string::npos);
  EXPECT_EQ(FormatModel(ParseModel(text, "model.json")), text);  // round trip
}

TEST(SensorNotDetermined, ThermalStrictAndJointFail) {
  const std::string& d = Fixture();
  ASSERT_FALSE(d.empty());
  testing::TempDir tmp;
  const std::string out = tmp.File("model.json");
  const CommandResult plain = RunChambercal("thermal " + d + "/fit.json -o " + out);
  EXPECT_EQ(plain.exit_code, 0) << plain.err;
  EXPECT_NE(plain.err.find("gyro not determined"), std::string::npos) << plain.err;
  EXPECT_NE(plain.err.find("marks it not_determined"), std::string::npos) << plain.err;
  std::filesystem::remove(out);
  testing::ExpectError(RunChambercal("thermal --strict " + d + "/fit.json -o " + out), 5,
                       "numerical", "gyro is not determined at any plateau");
  testing::ExpectNoOutput(out);
  testing::ExpectError(RunChambercal("thermal --joint --plateaus " + d + "/plateaus.json " + d +
                                     "/fit.json -o " + out),
                       2, "usage", "--joint refines both sensors");
  testing::ExpectNoOutput(out);
}

// apply: accelerometer calibrated (|a| = g at a static sample to well
// within the calibration's error), gyroscope raw and labelled so.
TEST(SensorNotDetermined, ApplyPassesTheUndeterminedSensorThrough) {
  const std::string& d = Fixture();
  ASSERT_FALSE(d.empty());
  testing::TempDir tmp;
  const std::string out = tmp.File("comp.csv");
  const CommandResult r =
      RunChambercal("apply " + d + "/model.json " + d + "/sim/log.csv -o " + out);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::vector<std::string> lines = testing::SplitLines(testing::Slurp(out));
  const std::vector<std::string> raw = testing::SplitLines(testing::Slurp(d + "/sim/log.csv"));
  bool accel_si = false, gyro_counts = false, marked = false;
  size_t header = 0;
  for (size_t i = 0; i < lines.size(); ++i) {
    accel_si |= lines[i] == "# accel_unit: m/s^2";
    gyro_counts |= lines[i] == "# gyro_unit: counts";
    marked |= lines[i].rfind("# uncalibrated: gyro (raw values passed through", 0) == 0;
    if (lines[i].rfind("t,", 0) == 0) header = i;
  }
  EXPECT_TRUE(accel_si && gyro_counts && marked) << testing::Slurp(out).substr(0, 800);
  size_t raw_header = 0;
  while (raw_header < raw.size() && raw[raw_header].rfind("t,", 0) != 0) ++raw_header;
  ASSERT_LT(raw_header + 1000, raw.size());
  ASSERT_LT(header + 1000, lines.size());
  // Row 1000 (a settled pose, the log starts with a rest): columns 5..7 are
  // the raw gyroscope, columns 2..4 the calibrated accelerometer.
  const auto got = testing::SplitCsv(lines[header + 1000]);
  const auto want = testing::SplitCsv(raw[raw_header + 1000]);
  for (int c = 5; c < 8; ++c) EXPECT_DOUBLE_EQ(std::stod(got[c]), std::stod(want[c])) << c;
  const double norm = std::hypot(std::stod(got[2]), std::stod(got[3]), std::stod(got[4]));
  // One sample: its noise (ADXL345, 0.4 mg/sqrt(Hz)-class at 100 Hz) is a
  // few mg; 0.1 m/s^2 (10 mg) is well above it and well below an
  // uncalibrated reading's error of the part's 10 % sensitivity tolerance.
  EXPECT_NEAR(norm, 9.80665, 0.1);
}

TEST(SensorNotDetermined, ExportAndReportRefuseTheModel) {
  const std::string& d = Fixture();
  ASSERT_FALSE(d.empty());
  testing::TempDir tmp;
  for (const std::string format : {"px4", "ardupilot", "header", "json"}) {
    const std::string out = tmp.File("export." + format);
    testing::ExpectError(
        RunChambercal("export " + d + "/model.json --format " + format + " -o " + out), 3, "input",
        "the model's gyro is not determined", d + "/model.json");
    testing::ExpectNoOutput(out);
  }
  testing::ExpectError(RunChambercal("fleet " + d + "/model.json -o " + tmp.File("fleet")), 3,
                       "input", "the fleet summary needs both sensors' calibration");
  testing::ExpectError(RunChambercal("db add " + d + "/model.json --db " + tmp.File("cal.db")), 3,
                       "input", "the calibration record needs both sensors' calibration");
  EXPECT_FALSE(std::filesystem::exists(tmp.File("cal.db")));
  const std::string report = tmp.File("report");
  testing::ExpectError(RunChambercal("report --plateaus " + d + "/plateaus.json --fit " + d +
                                     "/fit.json --model " + d + "/model.json -o " + report),
                       3, "input", "the datasheet needs both sensors' calibration");
  EXPECT_FALSE(std::filesystem::exists(report));
}

}  // namespace
}  // namespace chambercal
