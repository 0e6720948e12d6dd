#include "thermal/apply.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text_util.h"
#include "tests/temp_dir.h"
#include "thermal/compensator.h"

namespace chambercal {
namespace {

namespace fs = std::filesystem;

// A linear model: k = 26 counts per unit (+0.01 per degC on x), b = 5
// counts (+0.1 per degC on x), no misalignment, valid 0..50 degC.
ThermalModel LinearModel() {
  ThermalModel m;
  m.unit_id = "u1";
  m.t_ref_c = 25;
  m.t_min_c = 0;
  m.t_max_c = 50;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& p = m.params[s][i];
      p.order = 1;
      p.coeffs = {i < 3 ? 26.0 : (i < 6 ? 5.0 : 0.0), i == kKx ? 0.01 : (i == kBx ? 0.1 : 0.0)};
      p.covariance = Eigen::Matrix2d::Zero();
    }
  }
  return m;
}

using chambercal::testing::TempDir;

std::vector<std::vector<std::string>> DataRows(const std::string& text, std::string* header) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    if (header->empty()) {
      *header = line;
      continue;
    }
    std::vector<std::string> r;
    for (auto f : SplitFields(line, ',')) r.emplace_back(f);
    rows.push_back(r);
  }
  return rows;
}

TEST(CompensatedLogWriter, WritesSiValuesAndFlagsClampedRows) {
  const TempDir tmp;
  const fs::path dir = tmp.path();
  const ThermalModel m = LinearModel();
  const std::string out = (dir / "c.csv").string();
  {
    CompensatedLogWriter w(m, out,
                           {{"format", "chambercal-log/1"},
                            {"unit", "u1"},
                            {"accel_unit", "counts"},
                            {"rate_hz", "100"}},
                           "log.csv", true, false);
    EXPECT_FALSE(w.Add(0.0, 25.0, Eigen::Vector3d(31, 5, -21), Eigen::Vector3d(5, 5, 5), 3));
    EXPECT_TRUE(w.Add(0.01, 60.5, Eigen::Vector3d(31, 5, -21), Eigen::Vector3d(5, 5, 5), -1));
    EXPECT_FALSE(fs::exists(out));  // atomic: nothing before Commit
    w.Commit();
    EXPECT_EQ(w.summary().rows, 2);
    EXPECT_EQ(w.summary().clamped_rows, 1);
  }
  const std::string text = ReadFile(out);
  EXPECT_NE(text.find("# accel_unit: m/s^2\n# gyro_unit: rad/s\n"), std::string::npos);
  EXPECT_NE(text.find("# unit: u1\n"), std::string::npos);
  EXPECT_EQ(text.find("accel_unit: counts"), std::string::npos);
  std::string header;
  const auto rows = DataRows(text, &header);
  EXPECT_EQ(header, "t,temp_c,ax,ay,az,gx,gy,gz,pose,clamped");
  ASSERT_EQ(rows.size(), 2u);
  // At 25 degC: (31 - 5) / 26 = 1, (5 - 5) / 26 = 0, (-21 - 5) / 26 = -1.
  double v;
  ASSERT_TRUE(ParseDouble(rows[0][2], &v));
  EXPECT_NEAR(v, 1.0, 1e-15);
  ASSERT_TRUE(ParseDouble(rows[0][4], &v));
  EXPECT_NEAR(v, -1.0, 1e-15);
  EXPECT_EQ(rows[0][8], "3");
  EXPECT_EQ(rows[0][9], "0");
  // At 60.5 degC the model is evaluated at 50: (31 - 7.5) / 26.25.
  const Compensator c(m);
  ASSERT_TRUE(ParseDouble(rows[1][2], &v));
  EXPECT_DOUBLE_EQ(v, c.Apply(Sensor::kAccel, Eigen::Vector3d(31, 5, -21), 50)[0]);
  EXPECT_NEAR(v, (31 - 7.5) / 26.25, 1e-15);
  EXPECT_EQ(rows[1][0], "0.01");
  EXPECT_EQ(rows[1][1], "60.5");
  EXPECT_EQ(rows[1][9], "1");
}

// A model with a g-sensitivity: K_g = 0.5 counts per m/s^2 on the diagonal
// plus 0.1 * (T - 25) on g_xy. The compensated gyro is T inv(K) (y - b -
// K_g f), f the compensated accelerometer output of the same sample: with
// the accel raw (31, 5, -21) at 25 degC, f = (1, 0, -1) m/s^2, so the gyro
// raw (5.5, 5, 4.5) is all offset and g-sensitivity and compensates to 0.
TEST(CompensatedLogWriter, TakesTheGSensitivityOffTheGyro) {
  ThermalModel m = LinearModel();
  std::array<ParamPolynomial, kNumGSensitivity> g;
  for (int i = 0; i < kNumGSensitivity; ++i) {
    g[i].order = 1;
    g[i].coeffs = {i % 4 == 0 ? 0.5 : 0.0, i == 1 ? 0.1 : 0.0};
    g[i].covariance = Eigen::Matrix2d::Zero();
  }
  m.g_sensitivity = g;
  const Compensator c(m);
  const Eigen::Vector3d accel_raw(31, 5, -21), gyro_raw(5.5, 5, 4.5);
  const Eigen::Vector3d f = c.Apply(Sensor::kAccel, accel_raw, 25);
  EXPECT_LT((f - Eigen::Vector3d(1, 0, -1)).norm(), 1e-15);
  EXPECT_LT(c.ApplyGyro(gyro_raw, f, 25).norm(), 1e-15);
  // Without K_g the same raw reads (0.5, 0, -0.5) / 26 rad/s.
  EXPECT_NEAR(c.Apply(Sensor::kGyro, gyro_raw, 25)[0], 0.5 / 26, 1e-15);
  // At 35 degC g_xy = 1: f = (0, 1, 0) adds K_g f = (1, 0.5, 0) counts.
  const Eigen::Vector3d f_y(0, 1, 0);
  const SensorParams p35 = m.Evaluate(Sensor::kGyro, 35);
  EXPECT_LT((c.ApplyGyro(p35.b + Eigen::Vector3d(1, 0.5, 0), f_y, 35)).norm(), 1e-14);
  const TempDir tmp;
  const std::string out = (tmp.path() / "c.csv").string();
  CompensatedLogWriter w(m, out, {{"format", "chambercal-log/1"}, {"unit", "u1"}}, "log.csv", false,
                         false);
  w.Add(0.0, 25.0, accel_raw, gyro_raw);
  w.Commit();
  std::string header;
  const auto rows = DataRows(ReadFile(out), &header);
  ASSERT_EQ(rows.size(), 1u);
  for (int k = 5; k < 8; ++k) {
    double v;
    ASSERT_TRUE(ParseDouble(rows[0][k], &v));
    EXPECT_EQ(v, 0.0) << header;
  }
}

// The model's text and the metadata go into comment lines: a line break in
// them must not put a line of its own (here a header) into the log.
TEST(CompensatedLogWriter, TextWithLineBreaksStaysInItsCommentLine) {
  const TempDir tmp;
  const fs::path dir = tmp.path();
  ThermalModel m = LinearModel();
  m.unit_id = "u1\nt,temp_c,ax,ay,az,gx,gy,gz";
  const std::string out = (dir / "c.csv").string();
  {
    CompensatedLogWriter w(m, out, {{"note", "a\r\n0,1,2,3,4,5,6,7"}}, "log.csv", false, false);
    w.Add(0.0, 25.0, Eigen::Vector3d(31, 5, -21), Eigen::Vector3d(5, 5, 5));
    w.Commit();
  }
  const std::string text = ReadFile(out);
  std::string header;
  const auto rows = DataRows(text, &header);
  EXPECT_EQ(header, "t,temp_c,ax,ay,az,gx,gy,gz,clamped") << text;
  EXPECT_EQ(rows.size(), 1u) << text;
  EXPECT_NE(text.find("model of unit u1 t,temp_c,ax,ay,az,gx,gy,gz, valid"), std::string::npos)
      << text;
  EXPECT_NE(text.find("# note: a  0,1,2,3,4,5,6,7\n"), std::string::npos) << text;
}

TEST(CompensatedLogWriter, RefusesLogsOfOtherUnitsAndEmptyLogs) {
  const TempDir tmp;
  const fs::path dir = tmp.path();
  const ThermalModel m = LinearModel();
  EXPECT_THROW(CompensatedLogWriter(m, (dir / "a.csv").string(), {{"gyro_unit", "rad/s"}},
                                    "log.csv", false, false),
               Error);
  {
    CompensatedLogWriter w(m, (dir / "b.csv").string(), {}, "log.csv", false, false);
    EXPECT_THROW(w.Commit(), Error);
  }
  EXPECT_FALSE(fs::exists(dir / "b.csv"));
}

// The command line: compensate a log and export a model end to end.
TEST(ApplyCommand, CompensatesALogEndToEnd) {
  const std::string bin = CHAMBERCAL_BINARY;
  const TempDir tmp;
  const fs::path dir = tmp.path();
  WriteModel(LinearModel(), (dir / "model.json").string());
  std::ofstream(dir / "log.csv") << "# format: chambercal-log/1\n# unit: u1\n"
                                    "# accel_unit: counts\n# gyro_unit: counts\n"
                                    "t,temp_c,ax,ay,az,gx,gy,gz,pose\n"
                                    "0,25,31,5,-21,5,5,5,2\n"
                                    "0.01,70,31,5,-21,5,5,5,-1\n";
  const std::string cmd = bin + " apply " + (dir / "model.json").string() + " " +
                          (dir / "log.csv").string() + " -o " + (dir / "out.csv").string() +
                          " 2> " + (dir / "err.txt").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << ReadFile((dir / "err.txt").string());
  std::string header;
  const auto rows = DataRows(ReadFile((dir / "out.csv").string()), &header);
  EXPECT_EQ(header, "t,temp_c,ax,ay,az,gx,gy,gz,pose,clamped");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0][2], "1");
  EXPECT_EQ(rows[1][9], "1");
  EXPECT_NE(ReadFile((dir / "err.txt").string()).find("1 clamped"), std::string::npos);
  // Refusing out-of-range rows names the line; no output appears.
  const std::string refuse = bin + " apply --refuse-outside-range " +
                             (dir / "model.json").string() + " " + (dir / "log.csv").string() +
                             " -o " + (dir / "out2.csv").string() + " 2> " +
                             (dir / "err2.txt").string();
  EXPECT_NE(std::system(refuse.c_str()), 0);
  EXPECT_NE(ReadFile((dir / "err2.txt").string()).find("log.csv:7"), std::string::npos)
      << ReadFile((dir / "err2.txt").string());
  EXPECT_FALSE(fs::exists(dir / "out2.csv"));
  // Export to the four formats.
  for (const char* f : {"px4", "ardupilot", "header", "json"}) {
    const std::string e = bin + " export " + (dir / "model.json").string() + " --format " + f +
                          " --accel-counts-per-si 26 --gyro-counts-per-si 26 -o " +
                          (dir / (std::string("m.") + f)).string() + " 2> " +
                          (dir / "err3.txt").string();
    EXPECT_EQ(std::system(e.c_str()), 0) << f << ": " << ReadFile((dir / "err3.txt").string());
    EXPECT_TRUE(fs::exists(dir / (std::string("m.") + f))) << f;
  }
}

}  // namespace
}  // namespace chambercal
