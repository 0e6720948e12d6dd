// A turntable-free session (Ferraris et al. 1995) through the command line:
// the plan datasets/plans/ferraris.csv (6 static faces, +z four times, and
// one 360-degree turn about each platform axis between static poses, as
// plan `rotation` rows) simulated at one plateau with smooth hand-like turns
// of about 1.9 s (peak 340 deg/s), then ingest -> fit (known orientation)
// -> thermal --constant, with and without the log's temperature column.
//
// Bound: the estimator is linear in (K inv(T), b) with Gaussian errors of
// the reported covariance (its noise is pooled from about 3000 static
// samples per axis, so the reported sigma is within 2 % of the actual one).
// Each of the 24 parameters must be within 4.75 reported sigma of the
// truth: P(|N(0,1)| > 4.75 / 1.02) = 3.2e-6 per parameter, so the chance
// that a correct implementation fails a session is at most 24 x 3.2e-6 =
// 7.7e-5 (< 1e-4), whatever the seed.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/artifacts.h"
#include "tests/hardening_util.h"
#include "tests/stat_util.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;

constexpr double kZ = 4.75;

std::string PlanPath() {
  return std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/plans/ferraris.csv";
}

// The log without its temp_c column (a logger without a temperature).
void DropTemperature(const std::string& in, const std::string& out) {
  std::string text;
  size_t drop = std::string::npos;
  for (const std::string& line : testing::SplitLines(testing::Slurp(in))) {
    if (line.empty() || line[0] == '#') {
      text += line + "\n";
      continue;
    }
    std::vector<std::string> f = testing::SplitCsv(line);
    if (drop == std::string::npos) {
      for (size_t i = 0; i < f.size(); ++i) {
        if (f[i] == "temp_c") drop = i;
      }
    }
    f.erase(f.begin() + static_cast<long>(drop));
    text += testing::JoinCsv(f) + "\n";
  }
  testing::WriteText(out, text);
}

// simulate -> ingest -> fit -> thermal in `dir`; checks every stage ran and
// returns the model.
ThermalModel RunSession(const std::string& dir, int seed, bool with_temperature,
                        const std::string& sim_args = "") {
  const std::string sim = "simulate --seed " + std::to_string(testing::TestSeed(seed)) +
                          " --plateaus=25 --settle-c-per-min 0.005 --move-rate-dps 360 --plan " +
                          PlanPath() + " " + sim_args + " -o " + dir + "/sim";
  EXPECT_EQ(RunChambercal(sim).exit_code, 0);
  std::string log = dir + "/sim/log.csv";
  if (!with_temperature) {
    DropTemperature(log, dir + "/no_temp.csv");
    log = dir + "/no_temp.csv";
  }
  for (const std::string& step :
       {"ingest " + log + " --plan " + dir + "/sim/plan.csv" +
            (with_temperature ? "" : " --column temp_c=-") + " -o " + dir + "/plateaus.json",
        "fit " + dir + "/plateaus.json -o " + dir + "/fit.json",
        "thermal --constant " + dir + "/fit.json -o " + dir + "/model.json"}) {
    const CommandResult r = RunChambercal(step);
    EXPECT_EQ(r.exit_code, 0) << step << "\n" << r.err;
  }
  return ReadModel(dir + "/model.json");
}

void ExpectWithinBound(const std::string& dir, const ThermalModel& m) {
  const TruthArtifact truth = ReadTruth(dir + "/sim/truth.json");
  const PlateausArtifact plateaus = ReadPlateaus(dir + "/plateaus.json");
  ASSERT_EQ(plateaus.plateaus.size(), 1u);
  // The three turns are kept as motion segments and become gyroscope poses.
  EXPECT_GE(plateaus.plateaus[0].motion.size(), 3u);
  EXPECT_EQ(plateaus.plan.rotations.size(), 3u);
  const FitArtifact fit = ReadFit(dir + "/fit.json");
  ASSERT_EQ(fit.plateaus.size(), 1u);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const SensorFit& f = fit.plateaus[0].sensor[si];
    EXPECT_TRUE(f.converged) << SensorName(s) << " " << f.status << " " << f.reason;
    EXPECT_TRUE(f.fixed_params.empty());  // all 12 estimated, none held by a gauge
    const ParamVector want = truth.plateaus.at(0).params[si];
    for (int i = 0; i < kNumParams; ++i) {
      const ParamPolynomial& p = m.params[si][i];
      ASSERT_EQ(p.coeffs.size(), 1u);
      const double sigma = std::sqrt(p.covariance(0, 0));
      ASSERT_GT(sigma, 0) << SensorName(s) << "." << ParamNames()[i];
      EXPECT_LE(std::abs(p.coeffs[0] - want[i]), kZ * sigma)
          << SensorName(s) << "." << ParamNames()[i] << " error " << p.coeffs[0] - want[i]
          << " sigma " << sigma;
    }
  }
}

TEST(Ferraris, SessionWithTemperature) {
  testing::TempDir tmp;
  const std::string dir = tmp.path().string();
  const ThermalModel m = RunSession(dir, 21, true);
  EXPECT_EQ(m.method, ModelMethod::kConstant);
  ExpectWithinBound(dir, m);
}

// A gyroscope with g-sensitivity (0.1 (deg/s)/g on the diagonal): the static
// faces determine K_g, and each turn's mean specific force (gravity turning
// with the fixture, weighted like the turn's raw output) enters its pose, so
// that K_g f does not read as scale. The 12 parameters of each sensor are
// checked as above (the truth file has the input-referred K_g, not the
// 12-parameter model's, so K_g itself is checked by the g-sensitivity tests).
TEST(Ferraris, SessionWithGSensitivity) {
  testing::TempDir tmp;
  const std::string dir = tmp.path().string();
  const ThermalModel m = RunSession(dir, 22, true, "--g-sensitivity-dps-per-g 0.1");
  ASSERT_TRUE(m.g_sensitivity.has_value());
  ExpectWithinBound(dir, m);
}

// Three plateaus: the two-stage thermal model of the session; the joint
// refinement, which evaluates plan poses only, refuses the plan's turns.
TEST(Ferraris, ThreePlateausTwoStage) {
  testing::TempDir tmp;
  const std::string d = tmp.path().string();
  for (const std::string& step :
       {"simulate --seed 24 --plateaus=-10,25,60 --move-rate-dps 360 --plan " + PlanPath() +
            " -o " + d + "/sim",
        "ingest " + d + "/sim/log.csv --plan " + d + "/sim/plan.csv -o " + d + "/plateaus.json",
        "fit " + d + "/plateaus.json -o " + d + "/fit.json",
        "thermal " + d + "/fit.json -o " + d + "/model.json"}) {
    const CommandResult r = RunChambercal(step);
    ASSERT_EQ(r.exit_code, 0) << step << "\n" << r.err;
  }
  const ThermalModel m = ReadModel(d + "/model.json");
  EXPECT_EQ(m.method, ModelMethod::kTwoStage);
  EXPECT_TRUE(m.Determined(Sensor::kGyro));
  testing::ExpectError(RunChambercal("thermal " + d + "/fit.json --plateaus " + d +
                                     "/plateaus.json --joint -o " + d + "/joint.json"),
                       2, "usage", "--joint does not use the plan's known-angle rotations");
}

TEST(Ferraris, SessionWithoutTemperature) {
  testing::TempDir tmp;
  const std::string dir = tmp.path().string();
  const ThermalModel m = RunSession(dir, 22, false);
  EXPECT_EQ(m.method, ModelMethod::kConstant);
  ExpectWithinBound(dir, m);
}

// Without its rotation rows the plan's static poses cannot determine the
// gyroscope's scale: fit marks it not_determined, the accelerometer is fitted.
TEST(Ferraris, WithoutRotationsTheGyroscopeIsNotDetermined) {
  testing::TempDir tmp;
  const std::string dir = tmp.path().string();
  std::string plan;
  for (const std::string& line : testing::SplitLines(testing::Slurp(PlanPath()))) {
    if (line.rfind("rotation,", 0) != 0) plan += line + "\n";
  }
  testing::WriteText(dir + "/plan.csv", plan);
  ASSERT_EQ(RunChambercal("simulate --seed 23 --plateaus=25 --settle-c-per-min 0.005 --plan " +
                          dir + "/plan.csv -o " + dir + "/sim")
                .exit_code,
            0);
  ASSERT_EQ(RunChambercal("ingest " + dir + "/sim/log.csv --plan " + dir + "/sim/plan.csv -o " +
                          dir + "/plateaus.json")
                .exit_code,
            0);
  const CommandResult r = RunChambercal("fit " + dir + "/plateaus.json -o " + dir + "/fit.json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const FitArtifact fit = ReadFit(dir + "/fit.json");
  EXPECT_TRUE(fit.plateaus[0].sensor[0].converged);
  EXPECT_EQ(fit.plateaus[0].sensor[1].status, kStatusNotDetermined);
}

// A rotation row the plan's up vectors contradict is refused with its line.
TEST(Ferraris, PlanRotationMustAgreeWithTheUpVectors) {
  testing::TempDir tmp;
  std::string plan = testing::Slurp(PlanPath());
  plan += "rotation,4,5,1,0,0,90\n";  // -z turned 90 deg about x is +y, not +x
  testing::WriteText(tmp.File("plan.csv"), plan);
  testing::ExpectError(RunChambercal("simulate --plateaus=25 --plan " + tmp.File("plan.csv") +
                                     " -o " + tmp.File("sim")),
                       3, "input", "rotation 4 -> 5", tmp.File("plan.csv"));
}

}  // namespace
}  // namespace chambercal
