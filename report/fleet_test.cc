#include "report/fleet.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <cmath>
#include <filesystem>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/sha256.h"
#include "report/outlier_threshold.h"
#include "report/report.h"
#include "report/testing/synthetic.h"
#include "report/text.h"
#include "tests/temp_dir.h"

namespace chambercal::report {
namespace {
namespace fs = std::filesystem;

using chambercal::testing::TempDir;

// The robust z itself against the fixed threshold 3.5, without the floor on
// the number of units.
FleetOptions NoFloor() {
  FleetOptions o;
  o.outlier_min_units = 1;
  o.outlier_z = 3.5;
  return o;
}

TEST(FleetStatistics, RobustZScoreFlagsOnlyTheOutlier) {
  FleetMetric m;
  m.values = {10.1, 9.9, 10.0, 10.2, 9.8, 10.05, NAN, 14.0};
  ComputeFleetStatistics(NoFloor(), 1, &m);
  EXPECT_EQ(m.n, 7);
  EXPECT_DOUBLE_EQ(m.median, 10.05);
  // Deviations from 10.05: .05 .15 .05 .15 .25 0 3.95 -> MAD = 0.15.
  EXPECT_NEAR(m.mad, 0.15, 1e-12);
  EXPECT_NEAR(m.z[7], 0.6745 * (14.0 - 10.05) / 0.15, 1e-9);
  EXPECT_TRUE(std::isnan(m.z[6]));
  EXPECT_EQ(m.outliers, (std::vector<int>{7}));
  EXPECT_DOUBLE_EQ(m.min, 9.8);
  EXPECT_DOUBLE_EQ(m.max, 14.0);
}

TEST(FleetStatistics, ZeroMadFallsBackToTheMeanAbsoluteDeviation) {
  FleetMetric m;
  m.values = {1, 1, 1, 1, 1, 1, 2};
  ComputeFleetStatistics(NoFloor(), 1, &m);
  EXPECT_EQ(m.mad, 0);
  // Mean absolute deviation 1/7, scale 1.2533/7: z = 7 / 1.2533 = 5.59.
  EXPECT_NEAR(m.z[6], 7 / 1.2533, 1e-9);
  EXPECT_EQ(m.outliers, (std::vector<int>{6}));
  FleetMetric same;
  same.values = {3, 3, 3};
  ComputeFleetStatistics(NoFloor(), 1, &same);
  EXPECT_TRUE(same.outliers.empty());
  // Round-off of identical values is not a spread.
  FleetMetric roundoff;
  roundoff.values = {120, 120, 120 * (1 + 2e-16), 120, 120 * (1 - 4e-16), 120};
  ComputeFleetStatistics(NoFloor(), 1, &roundoff);
  EXPECT_TRUE(roundoff.outliers.empty());
}

TEST(FleetStatistics, FewerUnitsThanTheFloorGetNoZ) {
  // Three units, one far off: the MAD is the smaller gap (0.1), the outlier's
  // z would be 0.6745 x 40 / 0.1 = 270. Below outlier_min_units (8) the
  // statistics are given but no unit is scored.
  FleetMetric m;
  m.values = {10.0, 10.1, 50.0};
  ComputeFleetStatistics(FleetOptions{}, 1, &m);
  EXPECT_EQ(m.n, 3);
  EXPECT_DOUBLE_EQ(m.median, 10.1);
  EXPECT_NEAR(m.mad, 0.1, 1e-12);
  EXPECT_FALSE(m.outliers_evaluated);
  EXPECT_TRUE(m.outliers.empty());
  for (double z : m.z) EXPECT_TRUE(std::isnan(z));
}

TEST(FleetStatistics, EightUnitsFlagTheOneOutlier) {
  // Deterministic by construction: seven evenly spaced clean values and one
  // far off. Median 3.5, deviations .5 .5 1.5 1.5 2.5 2.5 3.5 96.5, MAD 2:
  // the clean units' |z| <= 0.6745 x 3.5 / 2 = 1.18, the outlier's
  // 0.6745 x 96.5 / 2 = 32.5, above z*(8) for one metric at α = 0.01 (9.0).
  FleetMetric m;
  m.values = {0, 1, 2, 100, 3, 4, 5, 6};
  ComputeFleetStatistics(FleetOptions{}, 1, &m);
  EXPECT_TRUE(m.outliers_evaluated);
  EXPECT_EQ(m.z_threshold, RobustZThreshold(8, 0.01));
  EXPECT_DOUBLE_EQ(m.mad, 2);
  EXPECT_EQ(m.outliers, (std::vector<int>{3}));
  EXPECT_NEAR(m.z[3], 0.6745 * 96.5 / 2, 1e-9);
  EXPECT_NEAR(m.z[0], -0.6745 * 3.5 / 2, 1e-9);
}

// `count` units in <root>/<unit>/ (model.json beside report/). Noise-free
// models, equal but for the accelerometer x bias: 35 (1 + 0.02 i) mg for
// unit i, evenly spaced, and 105 mg for unit `outlier`, which fails the
// consumer limit (80 mg) and stands out.
struct Batch {
  std::vector<FleetUnit> units;
};

Batch MakeBatch(const std::string& root, bool write_reports, int count = 6, int outlier = 4) {
  Batch b;
  for (int i = 0; i < count; ++i) {
    testing::SyntheticOptions o;
    o.unit_id = "IMU-" + std::to_string(100 + i);
    o.seed = 11 + i;
    o.accel_bias_scale = i == outlier ? 3.0 : 1.0 + 0.02 * i;
    o.with_noise = false;
    const auto u = testing::MakeSyntheticUnit(o);
    const std::string dir = root + "/" + o.unit_id;
    MakeDirectories(dir);
    if (write_reports && i != 5) {  // unit 5 has no report: its link is marked
      ReportOptions ro;
      ro.use_profile = false;
      ro.dpi = 40;
      ro.write_pdf = i % 2 == 0;
      WriteReport(ro, u.plateaus, u.fit, u.model, dir + "/report");
    }
    FleetUnit fu;
    fu.model_path = dir + "/model.json";
    fu.model = u.model;
    fu.fit_path = dir + "/fit.json";
    fu.fit = u.fit;
    b.units.push_back(fu);
  }
  return b;
}

TEST(WriteFleetReport, DistributionsYieldOutliersAndLinks) {
  TempDir tmp;
  const Batch b = MakeBatch(tmp.File("units"), true);
  FleetOptions o;
  o.dpi = 50;
  const std::string out = tmp.File("fleet");
  const FleetSummary s = WriteFleetReport(o, b.units, out);
  EXPECT_EQ(s.units, 6);
  EXPECT_EQ(s.failed, 1);
  EXPECT_EQ(s.passed, 5);
  EXPECT_NE(s.BriefReport().find("yield 83.3 %"), std::string::npos) << s.BriefReport();
  // Six units: fewer than the robust z needs, no outlier flags.
  EXPECT_TRUE(s.outliers.empty());

  EXPECT_EQ(fs::exists(out + "/index.html") && fs::exists(out + "/fleet.pdf") &&
                fs::exists(out + "/fleet.csv"),
            true);
  EXPECT_TRUE(fs::exists(out + "/fleet_accel_bias.png"));
  EXPECT_TRUE(fs::exists(out + "/fleet_gyro_residuals.png"));
  EXPECT_EQ(std::set<std::string>({"fleet", "units"}), [&] {
    std::set<std::string> n;
    for (const auto& e : fs::directory_iterator(tmp.path())) n.insert(e.path().filename());
    return n;
  }());

  // Links are relative to the fleet folder and resolve (except unit 5's and
  // the datasheets that were not written, which are marked).
  const std::string html = ReadFile(out + "/index.html");
  EXPECT_NE(html.find("href=\"../units/IMU-100/report/index.html\""), std::string::npos);
  EXPECT_NE(html.find("href=\"../units/IMU-100/report/datasheet.pdf\""), std::string::npos);
  EXPECT_EQ(html.find("href=\"../units/IMU-105/"), std::string::npos);  // no report: no link
  EXPECT_NE(html.find(">not found<"), std::string::npos);
  size_t pos = 0;
  int resolved = 0;
  while ((pos = html.find("href=\"../units/", pos)) != std::string::npos) {
    pos += 6;
    const std::string href = html.substr(pos, html.find('"', pos) - pos);
    if (fs::exists(out + "/" + href)) ++resolved;
  }
  EXPECT_EQ(resolved, 5 + 3);  // 5 reports, datasheets of units 0, 2, 4

  // CSV: header plus one row per unit, values round-trip.
  const std::string csv = ReadFile(out + "/fleet.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 7);
  EXPECT_NE(csv.find("\"IMU-104\",FAIL,"), std::string::npos);
}

TEST(WriteFleetReport, EscapesUnitIds) {
  TempDir tmp;
  Batch b = MakeBatch(tmp.File("units"), false);
  b.units[0].model.unit_id = "<script>alert('x')</script>";
  b.units[0].fit->unit_id = b.units[0].model.unit_id;
  FleetOptions o;
  o.dpi = 40;
  o.write_pdf = false;
  o.report_pattern = tmp.File("reports/{unit}");
  const std::string report_dir = tmp.File("reports/") + b.units[0].model.unit_id;
  MakeDirectories(report_dir);
  WriteFileAtomic(report_dir + "/index.html", "report");
  WriteFleetReport(o, b.units, tmp.File("fleet"));
  const std::string html = ReadFile(tmp.File("fleet/index.html"));
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_NE(html.find("&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;"), std::string::npos);
  // The unit id in the link is percent-encoded.
  EXPECT_NE(html.find("href=\"../reports/%3Cscript%3Ealert%28%27x%27%29%3C/script%3E/index.html\""),
            std::string::npos);
}

TEST(WriteFleetReport, RejectsDuplicateUnitsAndMismatchedFits) {
  TempDir tmp;
  Batch b = MakeBatch(tmp.File("units"), false);
  FleetOptions o;
  std::vector<FleetUnit> dup = {b.units[0], b.units[0]};
  try {
    WriteFleetReport(o, dup, tmp.File("fleet"));
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
  }
  std::vector<FleetUnit> mismatched = {b.units[0], b.units[1]};
  mismatched[1].fit = b.units[2].fit;
  EXPECT_THROW(WriteFleetReport(o, mismatched, tmp.File("fleet")), Error);
  EXPECT_THROW(WriteFleetReport(o, {}, tmp.File("fleet")), Error);
  EXPECT_FALSE(fs::exists(tmp.File("fleet")));
}

TEST(WriteFleetReport, ModelsWithoutFitsStillSummarise) {
  TempDir tmp;
  Batch b = MakeBatch(tmp.File("units"), false);
  for (auto& u : b.units) u.fit.reset();
  FleetOptions o;
  o.dpi = 40;
  o.write_pdf = false;
  const FleetSummary s = WriteFleetReport(o, b.units, tmp.File("fleet"));
  EXPECT_EQ(s.units_with_fit, 0);
  EXPECT_EQ(s.warnings.size(), 6u);
  EXPECT_FALSE(fs::exists(tmp.File("fleet/fleet_accel_residuals.png")));
  EXPECT_EQ(s.failed, 1);  // unit 4's bias still fails from the model alone
}

TEST(WriteFleetReport, ThreeUnitsAreJudgedAgainstTheLimitsOnly) {
  TempDir tmp;
  const Batch b = MakeBatch(tmp.File("units"), false, 3, /*outlier=*/2);
  FleetOptions o;
  o.dpi = 40;
  o.write_pdf = false;
  const FleetSummary s = WriteFleetReport(o, b.units, tmp.File("fleet"));
  // Unit 2's bias fails its limit; without the floor its robust z would be
  // 0.6745 x 69.3 / 0.7 = 67 (see FewerUnitsThanTheFloorGetNoZ).
  EXPECT_TRUE(s.outliers.empty());
  EXPECT_EQ(s.failed, 1);
  EXPECT_NE(s.BriefReport().find("no outlier flags (robust z needs >= 8 units)"), std::string::npos)
      << s.BriefReport();
  const std::string html = ReadFile(tmp.File("fleet/index.html"));
  EXPECT_NE(html.find("no outlier flags: the robust z needs ≥ 8 units, these 3 are judged "
                      "against the limits only"),
            std::string::npos);
  EXPECT_NE(html.find("for metrics of at least 8 units"), std::string::npos);
  EXPECT_NE(html.find("n/a (n &lt; 8)"), std::string::npos);
}

TEST(WriteFleetReport, NineUnitsFlagTheInjectedOutlierOnly) {
  // Models only, so every metric comes from the noise-free models: all equal
  // across units but the accelerometer x bias, 35 (1 + 0.02 i) mg for the
  // eight clean units and 105 mg for unit 4. Median 38.5 mg, MAD 2.1 mg: the
  // clean units' |z| <= 0.6745 x 3.5 / 2.1 = 1.12, unit 4's 0.6745 x 66.5 /
  // 2.1 = 21.4; the other metrics have no spread. Deterministic by
  // construction. 48 metrics are scored (no residuals without fits).
  TempDir tmp;
  Batch b = MakeBatch(tmp.File("units"), false, 9);
  for (auto& u : b.units) u.fit.reset();
  FleetOptions o;
  o.dpi = 40;
  o.write_pdf = false;
  // At α = 0.01, z*(9) is above 21.4: nothing is flagged.
  ASSERT_GT(RobustZThreshold(9, 0.01 / 48), 21.4);
  FleetSummary s = WriteFleetReport(o, b.units, tmp.File("fleet"));
  EXPECT_TRUE(s.outliers.empty());
  std::string html = ReadFile(tmp.File("fleet/index.html"));
  EXPECT_NE(html.find("outliers: a unit is flagged when its |robust z| exceeds z*(n) = " +
                      FormatFixed(RobustZThreshold(9, 0.01 / 48), 1) +
                      " for n = 9, the level at which n clean units get any flag on the 48 "
                      "metrics scored (those of ≥ 8 units) with probability ≤ 0.01"),
            std::string::npos);
  // At α = 0.5 (z*(9) below 21.4) unit 4 is flagged, and only it.
  o.outlier_alpha = 0.5;
  ASSERT_LT(RobustZThreshold(9, 0.5 / 48), 21.4);
  s = WriteFleetReport(o, b.units, tmp.File("fleet"));
  ASSERT_EQ(s.outliers.size(), 1u);
  EXPECT_EQ(s.outliers[0], "IMU-104: accel b_x (z = 21.4)");
  // A fixed threshold replaces z*(n), and the page says so.
  o.outlier_alpha = 0.01;
  o.outlier_z = 3.5;
  EXPECT_EQ(WriteFleetReport(o, b.units, tmp.File("fleet")).outliers.size(), 1u);
  html = ReadFile(tmp.File("fleet/index.html"));
  EXPECT_NE(html.find("outliers: |robust z| &gt; 3.5 (fixed, no false-flag control) for metrics "
                      "of ≥ 8 units"),
            std::string::npos);
  // The same fleet with the floor above its size flags nothing.
  o.outlier_min_units = 10;
  EXPECT_TRUE(WriteFleetReport(o, b.units, tmp.File("fleet")).outliers.empty());
  o.outlier_min_units = 0;
  EXPECT_THROW(WriteFleetReport(o, b.units, tmp.File("fleet")), Error);
  o.outlier_min_units = 8;
  o.outlier_alpha = 0;
  EXPECT_THROW(WriteFleetReport(o, b.units, tmp.File("fleet")), Error);
}

TEST(WriteFleetReport, NamesTheProfileByContentHashNotByPath) {
  const std::string dir = std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/profiles";
  if (!fs::exists(dir + "/mpu6050.json")) GTEST_SKIP() << "no shipped profiles";
  TempDir tmp;
  const Batch b = MakeBatch(tmp.File("units"), false, 3);
  FleetOptions o;
  o.dpi = 40;
  o.profiles_dir = dir;
  const std::string identity =
      "mpu6050 (sha256 " + Sha256Hex(ReadFile(dir + "/mpu6050.json")).substr(0, 16) + ")";
  // By name from the profiles folder, and by the file's path.
  for (const std::string& profile : {std::string("mpu6050"), dir + "/mpu6050.json"}) {
    SCOPED_TRACE(profile);
    o.sensor_profile = profile;
    WriteFleetReport(o, b.units, tmp.File("fleet"));
    const std::string html = ReadFile(tmp.File("fleet/index.html"));
    EXPECT_NE(html.find("sensor profile " + identity), std::string::npos);
    EXPECT_NE(html.find("consumer MEMS, mpu6050 profile (default)"), std::string::npos);
    EXPECT_EQ(html.find(CHAMBERCAL_SOURCE_DIR), std::string::npos);
  }
}

}  // namespace
}  // namespace chambercal::report
