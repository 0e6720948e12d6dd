// simulate -> ingest -> fit -> thermal -> report through the command line,
// checked against the simulator's ground truth.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "core/artifacts.h"
#include "fit/fit_stage.h"
#include "fit/static_fit.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::RunChambercal;
using testing::TempDir;

// A sweep small enough for a test: three plateaus, the default 27-pose plan at
// 100 Hz with 4 s holds (about 400 samples per pose). The fixture waits until
// the sensor's temperature changes by less than 0.005 degC/min, so that over
// a ~3 min tumble the temperature moves by < 0.02 degC and the per-plateau
// model (constant parameters within a plateau) holds to well below the noise.
std::string SimulateArgs(int seed, const std::string& dir) {
  return "simulate --seed " + std::to_string(seed) +
         " --plateaus=-20,25,70 --settle-c-per-min 0.005 --noise-interval-s 20 -o " + dir;
}

void RunPipeline(const TempDir& tmp, int seed) {
  const std::string d = tmp.path().string();
  auto check = [](const testing::CommandResult& r, const char* stage) {
    ASSERT_EQ(r.exit_code, 0) << stage << " failed: " << r.err;
  };
  check(RunChambercal(SimulateArgs(seed, d + "/sim")), "simulate");
  check(RunChambercal("ingest " + d + "/sim/log.csv --plan " + d + "/sim/plan.csv -o " + d +
                      "/plateaus.json"),
        "ingest");
  check(RunChambercal("fit " + d + "/plateaus.json -o " + d + "/fit.json"), "fit");
  check(RunChambercal("thermal " + d + "/fit.json -o " + d + "/model.json"), "thermal");
  check(RunChambercal("report --plateaus " + d + "/plateaus.json --fit " + d + "/fit.json --model " +
                      d + "/model.json -o " + d + "/report"),
        "report");
}

// The tolerance of each recovered parameter comes from the Cramer-Rao bound of
// the plateau's training poses, evaluated at the TRUE parameters with the TRUE
// noise: per-sample variance sigma^2 = (density * sqrt(rate_hz))^2 plus the
// 1/12 count^2 of rounding to integer counts (uniform quantisation noise, valid
// because sigma is comparable to or larger than one count), divided by each
// pose's sample count. The ML estimate is unbiased to first order with that
// covariance, so |error| <= 5 sigma fails with probability < 6e-7 per parameter;
// over 3 plateaus x 24 parameters the chance of a false failure is < 5e-5.
// The remaining systematic error (temperature drift within the plateau, bounded
// by 0.02 degC x |d theta / dT|) is added.
TEST(EndToEnd, RecoversEveryParameterAtEveryPlateau) {
  TempDir tmp;
  RunPipeline(tmp, 11);
  if (HasFatalFailure()) return;
  const TruthArtifact truth = ReadTruth(tmp / "sim/truth.json");
  const PlateausArtifact plateaus = ReadPlateaus(tmp / "plateaus.json");
  const FitArtifact fit = ReadFit(tmp / "fit.json");
  ASSERT_EQ(fit.plateaus.size(), truth.plateaus.size());
  ASSERT_EQ(plateaus.plateaus.size(), truth.plateaus.size());
  // The joint refinement on the command line, with the order rule chosen
  // there: model.json says which rule ran for each sensor.
  const std::string d = tmp.path().string();
  for (const auto& [flag, rule] : {std::pair<std::string, std::string>{"grow", "score_growth"},
                                   {"aic", "joint_aic"}}) {
    const testing::CommandResult r =
        RunChambercal("thermal " + d + "/fit.json --plateaus " + d + "/plateaus.json --joint " +
                      "--joint-selection " + flag + " -o " + d + "/joint_" + flag + ".json");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const ThermalModel m = ReadModel(tmp / ("joint_" + flag + ".json"));
    ASSERT_TRUE(m.joint);
    for (Sensor sensor : kSensors) {
      EXPECT_EQ(JointOrderRuleName(m.joint->sensor[static_cast<int>(sensor)].selection), rule)
          << flag;
    }
  }
  // The report stage ran on the same artifacts and wrote both deliverables.
  EXPECT_TRUE(std::filesystem::exists(tmp / "report/index.html"));
  EXPECT_TRUE(std::filesystem::exists(tmp / "report/datasheet.pdf"));
  for (size_t p = 0; p < fit.plateaus.size(); ++p) {
    const auto& tp = truth.plateaus[p];
    EXPECT_NEAR(fit.plateaus[p].temp_c, tp.temp_c, 0.05) << "plateau " << p;
    for (Sensor sensor : kSensors) {
      const int s = static_cast<int>(sensor);
      const SensorFit& sf = fit.plateaus[p].sensor[s];
      ASSERT_TRUE(sf.converged) << sf.status;
      std::vector<PoseObservation> obs;
      for (const PoseStats& ps : plateaus.plateaus[p].poses) {
        PoseObservation o;
        o.pose = ps.pose;
        o.s_true_si = TrueInput(sensor, plateaus.plan.poses[plateaus.plan.Find(ps.pose)],
                                truth.gravity_mps2);
        o.n_samples = ps.n_samples;
        // The training flag as the fit used it (its per-pose residuals).
        o.train = false;
        for (const PoseResidual& r : sf.residuals) {
          if (r.pose == ps.pose && r.kind == "pose") o.train = r.train;
        }
        obs.push_back(o);
      }
      const Eigen::Vector3d sigma = truth.noise_density[s] * std::sqrt(truth.rate_hz);
      const Eigen::Matrix3d sample_cov =
          Eigen::Matrix3d((sigma.cwiseAbs2().array() + 1.0 / 12.0).matrix().asDiagonal());
      const ParamMatrix crb =
          CramerRaoBound(SensorParams::FromVector(tp.params[s]), obs, sample_cov);
      const double dt = tp.temp_c - truth.t_ref_c;
      for (int i = 0; i < kNumParams; ++i) {
        const auto& c = truth.coeffs[s][i];
        const double slope = c[1] + 2 * c[2] * dt + 3 * c[3] * dt * dt;
        const double tol = 5 * std::sqrt(crb(i, i)) + 0.02 * std::abs(slope);
        EXPECT_NEAR(sf.params[i], tp.params[s][i], tol)
            << "plateau " << p << " " << SensorName(sensor) << "." << ParamNames()[i];
      }
    }
  }
}

// The fit's reported standard deviations against the spread of the errors
// over seeds: for each parameter, the RMS of (estimate - truth) / reported std
// over 6 seeds x 3 plateaus = 18 draws must be within a factor 1.5 of 1. For a
// correct std, RMS^2 ~ chi2_18 / 18: P(RMS > 1.5) = 1e-4, P(RMS < 1/1.5) = 2e-2
// per parameter; the seeds are fixed, so the outcome is reproducible.
TEST(EndToEnd, ReportedStdMatchesSpreadOverSeeds) {
  std::array<ParamVector, 2> sum_z2{ParamVector::Zero(), ParamVector::Zero()};
  int draws = 0;
  for (int seed = 101; seed <= 106; ++seed) {
    TempDir tmp;
    RunPipeline(tmp, seed);
    if (HasFatalFailure()) return;
    const TruthArtifact truth = ReadTruth(tmp / "sim/truth.json");
    const FitArtifact fit = ReadFit(tmp / "fit.json");
    ASSERT_EQ(fit.plateaus.size(), truth.plateaus.size());
    for (size_t p = 0; p < fit.plateaus.size(); ++p) {
      for (int s = 0; s < 2; ++s) {
        const SensorFit& sf = fit.plateaus[p].sensor[s];
        const ParamVector sd = sf.covariance.diagonal().cwiseSqrt();
        sum_z2[s] += ((sf.params - truth.plateaus[p].params[s]).cwiseQuotient(sd)).cwiseAbs2();
      }
      ++draws;
    }
  }
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      const double rms = std::sqrt(sum_z2[s][i] / draws);
      std::printf("%s.%s rms(error/std) = %.3f over %d draws\n",
                  SensorName(static_cast<Sensor>(s)), ParamNames()[i], rms, draws);
      EXPECT_GT(rms, 1 / 1.5) << SensorName(static_cast<Sensor>(s)) << "." << ParamNames()[i];
      EXPECT_LT(rms, 1.5) << SensorName(static_cast<Sensor>(s)) << "." << ParamNames()[i];
    }
  }
}

}  // namespace
}  // namespace chambercal
