// An offsets-only ramp log (the unit held still at +z while the chamber
// ramps, as PX4's and ArduPilot's own thermal calibrations record it), CSV
// and PX4 ULog, through ingest (ramp bins, runs cut at the bin edges) ->
// fit --mode offsets -> thermal -> export px4 / ardupilot; the recovered
// offsets against the simulator's truth, and a base model's scales carried.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "tests/stat_util.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

// Chamber 0 -> 40 degC at 4 degC/min, 50 Hz, the plan a single static pose
// (+z, where the simulator also rests during ramps and soaks): the unit
// never moves. SI outputs (a ULog is SI). Bins of 2 degC.
const char kPlan[] = "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n0,0,0,1,0,0,0\n";
const char kSimulate[] =
    "simulate --si --no-pose-column --no-chamber-column --rate-hz 50 --plateaus=0,40 "
    "--start-c 0 --ramp-c-per-min 4 --min-soak-s 60 --max-soak-s 120 --noise-interval-s 10 "
    "--hold-s 30 --dwell-after-s 10 --tail-s 10";
const char kIngestRamp[] = " --ramp-bin-c 2 --ramp-split-runs";

void RunStep(const std::string& step) {
  const CommandResult r = RunChambercal(step);
  ASSERT_EQ(r.exit_code, 0) << step << "\n" << r.err;
}

void WritePlan(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  ASSERT_NE(f, nullptr);
  std::fputs(kPlan, f);
  std::fclose(f);
}

// Simulates into dir/sim (format csv or ulog) and ingests into
// dir/plateaus.json; returns the log's path.
std::string SimulateAndIngest(const std::string& dir, const std::string& format, int seed) {
  WritePlan(dir + "/plan.csv");
  RunStep(std::string(kSimulate) + " --format " + format + " --seed " +
          std::to_string(testing::TestSeed(seed)) +
          " --plan " + dir + "/plan.csv -o " + dir + "/sim");
  const std::string log = dir + "/sim/" + (format == "ulog" ? "log.ulg" : "log.csv");
  RunStep("ingest " + log + kIngestRamp + " -o " + dir + "/plateaus.json");
  return log;
}

// The model of the truth's cubics (the base model a full calibration would
// have given), zero covariance, valid over [t_min, t_max].
ThermalModel TruthModel(const TruthArtifact& truth, const std::string& unit, double t_min,
                        double t_max) {
  ThermalModel m;
  m.unit_id = unit;
  m.units = truth.units;
  m.t_ref_c = truth.t_ref_c;
  m.t_min_c = t_min;
  m.t_max_c = t_max;
  m.criterion = "aic";
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& p = m.params[s][i];
      p.order = 3;
      p.coeffs.assign(truth.coeffs[s][i].begin(), truth.coeffs[s][i].end());
      p.covariance = Eigen::MatrixXd::Zero(4, 4);
    }
  }
  return m;
}

// Bound on |fitted - truth| of offset axis a of `sensor` at dt = T - t_ref
// for the polynomial `p` fitted to the plateau means (relative to dt0 when
// `relative`: the drift p(T) - p(T0)). Two parts:
// - noise: z sigma, sigma from the model's coefficient covariance (the GLS
//   covariance of the bin means, inflated by chi2/dof when above 1);
// - bias of each bin mean: the mean of a cubic b over a bin's samples
//   differs from b at their mean temperature by at most max|b''| R^2 / 2
//   (R: the bin's temperature range), plus |b'| x 0.005 degC (the
//   temperature reading's 0.01 degC rounding); these enter the fitted value
//   through the weighted least-squares gain g(T) (computed here from the bin
//   temperatures and the fit's variances), so at most sum_i |g_i| e_i.
double Bound(const ParamPolynomial& p, const std::array<double, 4>& c, const FitArtifact& fit,
             const PlateausArtifact& plateaus, int sensor, int a, double t_ref, double dt,
             double dt0, bool relative, double z) {
  const int n = static_cast<int>(fit.plateaus.size());
  const int k = p.order + 1;
  Eigen::MatrixXd A(n, k);
  Eigen::VectorXd w(n), e(n);
  auto d1 = [&](double x) { return c[1] + 2 * c[2] * x + 3 * c[3] * x * x; };
  auto d2 = [&](double x) { return 2 * c[2] + 6 * c[3] * x; };
  for (int i = 0; i < n; ++i) {
    const PlateauFit& pf = fit.plateaus[static_cast<size_t>(i)];
    const double x = pf.temp_c - t_ref;
    double pw = 1;
    for (int j = 0; j < k; ++j, pw *= x) A(i, j) = pw;
    w[i] = 1 / pf.sensor[sensor].covariance(kBx + a, kBx + a);
    const Plateau& pl = plateaus.plateaus[static_cast<size_t>(i)];
    const double lo = pl.temp_min_c - t_ref, hi = pl.temp_max_c - t_ref, r = hi - lo;
    e[i] = 0.5 * std::max(std::abs(d2(lo)), std::abs(d2(hi))) * r * r +
           0.005 * std::max(std::abs(d1(lo)), std::abs(d1(hi)));
  }
  const Eigen::MatrixXd gain =
      (A.transpose() * w.asDiagonal() * A).ldlt().solve(A.transpose() * w.asDiagonal());
  Eigen::VectorXd v(k);
  double pw = 1, pw0 = 1;
  for (int j = 0; j < k; ++j, pw *= dt, pw0 *= dt0) v[j] = relative ? pw - pw0 : pw;
  const double sigma = std::sqrt(std::max(0.0, v.dot(p.covariance * v)));
  return z * sigma + (gain.transpose() * v).cwiseAbs().dot(e);
}

// Two-sided Gaussian tests on the noise part: 2 formats x (gyroscope 3 axes
// x 5 temperatures without a base model + 2 sensors x 3 axes x 5 with one)
// = 90; z = 4.9 gives P(|N(0,1)| > z) = 9.6e-7 each, so by the union bound
// P(any false failure) <= 90 x 9.6e-7 = 8.6e-5 <= 1e-4 for any seed. (The
// bin variances are estimated from thousands of samples each: their
// relative error, about 1 / sqrt(2 n), moves z by < 2 %.)
constexpr double kZ = 4.9;

void ExpectOffsetsNearTruth(const std::string& dir, bool accel_relative) {
  const ThermalModel m = ReadModel(dir + "/model.json");
  const TruthArtifact truth = ReadTruth(dir + "/sim/truth.json");
  const FitArtifact fit = ReadFit(dir + "/fit.json");
  const PlateausArtifact plateaus = ReadPlateaus(dir + "/plateaus.json");
  ASSERT_EQ(m.method, ModelMethod::kOffsets);
  ASSERT_DOUBLE_EQ(m.t_ref_c, truth.t_ref_c);
  for (int s = 0; s < 2; ++s) {
    const bool relative = s == 0 && accel_relative;
    for (int a = 0; a < 3; ++a) {
      const ParamPolynomial& p = m.params[s][kBx + a];
      const auto& c = truth.coeffs[s][kBx + a];
      auto cubic = [&](double x) { return c[0] + x * (c[1] + x * (c[2] + x * c[3])); };
      const double dt0 = 0.5 * (m.t_min_c + m.t_max_c) - m.t_ref_c;
      for (int q = 0; q < 5; ++q) {
        const double dt = m.t_min_c + (m.t_max_c - m.t_min_c) * q / 4.0 - m.t_ref_c;
        const double got = relative ? p.Evaluate(dt) - p.Evaluate(dt0) : p.Evaluate(dt);
        const double want = relative ? cubic(dt) - cubic(dt0) : cubic(dt);
        const double bound = Bound(p, c, fit, plateaus, s, a, m.t_ref_c, dt, dt0, relative, kZ);
        // (+ 1e-12: at dt0 both sides are differences of equal numbers.)
        EXPECT_LE(std::abs(got - want), bound + 1e-12)
            << SensorName(static_cast<Sensor>(s)) << " b" << a << " at " << dt + m.t_ref_c
            << " degC: model " << got << ", truth " << want;
      }
    }
  }
}

// Steps both formats share after ingest; `base` empty or "--base-model x".
void FitThermalExport(const std::string& d, const std::string& base) {
  RunStep("fit " + d + "/plateaus.json --mode offsets " + base + " -o " + d + "/fit.json");
  RunStep("thermal " + d + "/fit.json --order 3 " + base + " -o " + d + "/model.json");
  RunStep("export " + d + "/model.json --format px4 -o " + d + "/tc.params");
  RunStep("export " + d + "/model.json --format ardupilot -o " + d + "/tcal.parm");
  const std::string px4 = testing::Slurp(d + "/tc.params");
  const std::string ap = testing::Slurp(d + "/tcal.parm");
  for (const char* name : {"TC_A0_X0_0", "TC_A0_TREF", "TC_G0_X0_2", "TC_G0_TMAX"}) {
    EXPECT_NE(px4.find(name), std::string::npos) << name << "\n" << px4;
  }
  for (const char* name : {"INS_TCAL1_ENABLE", "INS_TCAL1_ACC1_X", "INS_TCAL1_GYR3_Z"}) {
    EXPECT_NE(ap.find(name), std::string::npos) << name << "\n" << ap;
  }
}

// The datasheet of a nominal-scale offsets model says so, and its
// sensitivity and misalignment rows are "n/a", never PASS.
void ExpectDatasheetStatesScope(const std::string& d) {
  RunStep("report --plateaus " + d + "/plateaus.json --fit " + d + "/fit.json --model " + d +
          "/model.json -o " + d + "/report");
  const std::string html = testing::Slurp(d + "/report/index.html");
  EXPECT_NE(html.find("scales nominal, not calibrated"), std::string::npos);
  EXPECT_NE(html.find("offsets-only ramp model"), std::string::npos);
  int rows = 0;
  for (size_t at = html.find("<tr>"); at != std::string::npos; at = html.find("<tr>", at + 1)) {
    const std::string row = html.substr(at, html.find("</tr>", at) - at);
    if (row.find("sensitivity") == std::string::npos &&
        row.find("misalignment at") == std::string::npos) {
      continue;
    }
    if (row.find("≤") == std::string::npos) continue;  // not a check row
    ++rows;
    EXPECT_EQ(row.find(">PASS<"), std::string::npos) << row;
    EXPECT_NE(row.find(">n/a<"), std::string::npos) << row;
  }
  EXPECT_GE(rows, 4);
}

class OffsetsRamp : public ::testing::TestWithParam<const char*> {};

// Nominal scales (no base model): the gyroscope offsets are absolute, the
// accelerometer's drift carries its scale's drift times 1 g, so only the
// gyroscope is compared with the truth here.
TEST_P(OffsetsRamp, NominalScalesGiveAbsoluteGyroOffsets) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  SimulateAndIngest(d, GetParam(), 11);
  FitThermalExport(d, "");
  const ThermalModel m = ReadModel(d + "/model.json");
  ASSERT_TRUE(m.scope.has_value());
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      const ParamScope want = i >= kBx && i <= kBz
                                  ? (s == 0 ? ParamScope::kDrift : ParamScope::kCalibrated)
                                  : ParamScope::kNominal;
      EXPECT_EQ((*m.scope)[s][i], want) << s << " " << ParamNames()[i];
    }
    // Nominal SI scales: exactly 1, no misalignment.
    EXPECT_EQ(m.params[s][kKx].coeffs, std::vector<double>{1.0});
    EXPECT_EQ(m.params[s][kAlphaZY].coeffs, std::vector<double>{0.0});
  }
  ExpectDatasheetStatesScope(d);
  const TruthArtifact truth = ReadTruth(d + "/sim/truth.json");
  const FitArtifact fit = ReadFit(d + "/fit.json");
  const PlateausArtifact plateaus = ReadPlateaus(d + "/plateaus.json");
  EXPECT_GE(fit.plateaus.size(), 15u);
  for (int a = 0; a < 3; ++a) {
    const ParamPolynomial& p = m.params[1][kBx + a];
    const auto& c = truth.coeffs[1][kBx + a];
    for (int q = 0; q < 5; ++q) {
      const double dt = m.t_min_c + (m.t_max_c - m.t_min_c) * q / 4.0 - m.t_ref_c;
      const double want = c[0] + dt * (c[1] + dt * (c[2] + dt * c[3]));
      EXPECT_LE(std::abs(p.Evaluate(dt) - want),
                Bound(p, c, fit, plateaus, 1, a, m.t_ref_c, dt, 0, false, kZ))
          << "gyro b" << a << " at " << dt + m.t_ref_c;
    }
  }
}

// With the truth as the base model: its scale and misalignment polynomials
// are carried unchanged, and both sensors' offsets match the truth (the
// accelerometer's as drift about mid-range).
TEST_P(OffsetsRamp, BaseModelScalesCarriedAndOffsetsMatchTruth) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  SimulateAndIngest(d, GetParam(), 12);
  const TruthArtifact truth = ReadTruth(d + "/sim/truth.json");
  const ThermalModel base = TruthModel(truth, "base-unit", -20, 60);
  WriteModel(base, d + "/base.json");
  FitThermalExport(d, "--base-model " + d + "/base.json");
  const ThermalModel m = ReadModel(d + "/model.json");
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      if (i >= kBx && i <= kBz) continue;
      EXPECT_EQ((*m.scope)[s][i], ParamScope::kBaseModel);
      EXPECT_EQ(m.params[s][i].coeffs, base.params[s][i].coeffs) << s << " " << ParamNames()[i];
    }
  }
  ExpectOffsetsNearTruth(d, true);
}

INSTANTIATE_TEST_SUITE_P(Formats, OffsetsRamp, ::testing::Values("csv", "ulog"));

// Without --ramp-split-runs the still log is one pose run in one bin: the
// offsets fit has one plateau and thermal refuses it, naming the remedy.
TEST(OffsetsRampRefusal, OneRunWithoutSplitting) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  WritePlan(d + "/plan.csv");
  RunStep(std::string(kSimulate) + " --plan " + d + "/plan.csv -o " + d + "/sim");
  RunStep("ingest " + d + "/sim/log.csv --ramp-bin-c 2 -o " + d + "/plateaus.json");
  const CommandResult f =
      RunChambercal("fit " + d + "/plateaus.json --mode offsets -o " + d + "/fit.json");
  ASSERT_EQ(f.exit_code, 0) << f.err;
  EXPECT_NE(f.err.find("--ramp-split-runs"), std::string::npos) << f.err;
  const CommandResult r = RunChambercal("thermal " + d + "/fit.json -o " + d + "/model.json");
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.err.find("1 usable plateau"), std::string::npos) << r.err;
}

// Options that do not fit together: usage errors (exit 2), nothing written.
TEST(OffsetsRampUsage, MismatchedOptions) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  SimulateAndIngest(d, "csv", 3);
  RunStep("fit " + d + "/plateaus.json --mode offsets -o " + d + "/fit.json");
  const TruthArtifact truth = ReadTruth(d + "/sim/truth.json");
  WriteModel(TruthModel(truth, "base-unit", -20, 60), d + "/base.json");
  const struct {
    std::string args, message;
  } cases[] = {
      {"ingest " + d + "/sim/log.csv --ramp-split-runs -o " + d + "/out.json",
       "--ramp-split-runs needs the continuous-ramp mode"},
      {"fit " + d + "/plateaus.json --base-model " + d + "/base.json -o " + d + "/out.json",
       "--base-model needs --mode offsets"},
      {"thermal " + d + "/fit.json --base-model " + d + "/base.json -o " + d + "/out.json",
       "fitted against nominal scales"},
  };
  for (const auto& c : cases) {
    const CommandResult r = RunChambercal(c.args);
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(d + "/out.json")) << c.args;
  }
}

}  // namespace
}  // namespace chambercal
