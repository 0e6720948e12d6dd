// simulate -> ingest -> fit -> thermal -> report through the command line,
// checked against the simulator's ground truth.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>

#include "core/artifacts.h"
#include "fit/fit_stage.h"
#include "fit/static_fit.h"
#include "tests/stat_util.h"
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
std::string SimulateArgs(uint64_t seed, const std::string& dir) {
  return "simulate --seed " + std::to_string(seed) +
         " --plateaus=-20,25,70 --settle-c-per-min 0.005 --noise-interval-s 20 -o " + dir;
}

void RunPipeline(const TempDir& tmp, uint64_t seed) {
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
// by 0.02 degC x |d theta / dT|) is added. The sweep's seed: 11, or one from
// CHAMBERCAL_TEST_SEED.
TEST(EndToEnd, RecoversEveryParameterAtEveryPlateau) {
  TempDir tmp;
  RunPipeline(tmp, testing::TestSeed(11));
  if (HasFatalFailure()) return;
  const TruthArtifact truth = ReadTruth(tmp.File("sim/truth.json"));
  const PlateausArtifact plateaus = ReadPlateaus(tmp.File("plateaus.json"));
  const FitArtifact fit = ReadFit(tmp.File("fit.json"));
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
    const ThermalModel m = ReadModel(tmp.File("joint_" + flag + ".json"));
    ASSERT_TRUE(m.joint);
    for (Sensor sensor : kSensors) {
      EXPECT_EQ(JointOrderRuleName(m.joint->sensor[static_cast<int>(sensor)].selection), rule)
          << flag;
    }
  }
  // The report stage ran on the same artifacts and wrote both deliverables.
  EXPECT_TRUE(std::filesystem::exists(tmp.File("report/index.html")));
  EXPECT_TRUE(std::filesystem::exists(tmp.File("report/datasheet.pdf")));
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
        const Pose& pose = plateaus.plan.poses[plateaus.plan.Find(ps.pose)];
        o.s_true_si = TrueInput(sensor, pose, truth.gravity_mps2);
        if (sensor == Sensor::kGyro) {
          o.force_si = TrueInput(Sensor::kAccel, pose, truth.gravity_mps2);
        }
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
      // With K_g estimated (the gyroscope, by default) it is a nuisance
      // parameter of the bound.
      const ParamMatrix crb =
          CramerRaoBound(SensorParams::FromVector(tp.params[s]), obs, sample_cov, false,
                         sf.g_sensitivity.use == GSensitivityUse::kEstimated);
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

// The largest systematic error of each parameter of plateau p: the
// temperature drift within the plateau (< 0.02 degC, see SimulateArgs) times
// the truth's slope d theta / dT there.
ParamVector DriftBound(const TruthArtifact& truth, size_t p, int s) {
  const double dt = truth.plateaus[p].temp_c - truth.t_ref_c;
  ParamVector bound;
  for (int i = 0; i < kNumParams; ++i) {
    const auto& c = truth.coeffs[s][i];
    bound[i] = 0.02 * std::abs(c[1] + 2 * c[2] * dt + 3 * c[3] * dt * dt);
  }
  return bound;
}

// Accepts sum_z2 = sum of n squared standardised errors when, for errors that
// are N(0, reported variance) up to the two effects below, it lies within the
// chi2_dof quantiles of tail probability `tail` each side:
//  - the reported variance is the inverse Fisher information with the noise
//    variance estimated from >= min_samples samples, so it is off by a factor
//    (1 + r) with |r| <= 5 sqrt(2 / min_samples) (a 5-sigma bound on the
//    sample variance's relative error, < 6e-7 per axis to be exceeded);
//  - a systematic error of whitened norm <= bias_norm (summed in squares over
//    the draws) moves sqrt(sum_z2) by at most bias_norm (triangle inequality).
void ExpectChiSquareWithin(double sum_z2, double dof, double tail, long long min_samples,
                           double bias_norm, const std::string& what) {
  const double r = 5 * std::sqrt(2.0 / static_cast<double>(min_samples));
  const double lo = std::sqrt(testing::ChiSquareLowerQuantile(tail, dof) / (1 + r)) - bias_norm;
  const double hi = std::sqrt(testing::ChiSquareUpperQuantile(tail, dof) * (1 + r)) + bias_norm;
  std::printf("%s: rms(z) = %.3f over %g dof, accepted [%.3f, %.3f]\n", what.c_str(),
              std::sqrt(sum_z2 / dof), dof, std::max(lo, 0.0) / std::sqrt(dof),
              hi / std::sqrt(dof));
  EXPECT_GT(std::sqrt(sum_z2), lo) << what;
  EXPECT_LT(std::sqrt(sum_z2), hi) << what;
}

// The fit's reported covariance against the spread of the errors over 6 seeds
// x 3 plateaus = 18 independent draws (independent noise per plateau and
// seed; another unit per seed). If the covariance C is right, per parameter
// sum (error / sd)^2 ~ chi2_18, and per sensor the Mahalanobis sum of
// e^T C^-1 e ~ chi2_(18 x 12) = chi2_216. Power (median statistic at the
// bound): the pooled check fails a covariance 1.5x too small or too large
// half the time, the per-parameter checks a single variance 3.6x too small
// or 9x too large.
// False-failure budget 1e-4: 24 parameters x 2 tails x 1e-6 plus 2 sensors x
// 2 tails x 1.25e-5 = 9.8e-5, plus the 5-sigma bounds of the noise variance
// estimates (ExpectChiSquareWithin; 6 x 6e-7). The fit is linear in b and
// nearly linear in k and alpha at this noise (the estimate's relative error
// is ~1e-4), so the errors are Gaussian to well within those margins. Seeds
// 101..106, or six from CHAMBERCAL_TEST_SEED.
TEST(EndToEnd, ReportedStdMatchesSpreadOverSeeds) {
  std::array<ParamVector, 2> sum_z2{ParamVector::Zero(), ParamVector::Zero()};
  std::array<ParamVector, 2> bias2{ParamVector::Zero(), ParamVector::Zero()};
  std::array<double, 2> sum_m2{0, 0}, bias_m2{0, 0};
  long long min_samples = std::numeric_limits<long long>::max();
  int draws = 0;
  for (int seed = 101; seed <= 106; ++seed) {
    TempDir tmp;
    RunPipeline(tmp, testing::TestSeed(seed));
    if (HasFatalFailure()) return;
    const TruthArtifact truth = ReadTruth(tmp.File("sim/truth.json"));
    const PlateausArtifact plateaus = ReadPlateaus(tmp.File("plateaus.json"));
    const FitArtifact fit = ReadFit(tmp.File("fit.json"));
    ASSERT_EQ(fit.plateaus.size(), truth.plateaus.size());
    for (size_t p = 0; p < fit.plateaus.size(); ++p) {
      long long samples = 0;
      for (const PoseStats& ps : plateaus.plateaus[p].poses) samples += ps.n_samples;
      min_samples = std::min(min_samples, samples);
      for (int s = 0; s < 2; ++s) {
        const SensorFit& sf = fit.plateaus[p].sensor[s];
        const ParamVector e = sf.params - truth.plateaus[p].params[s];
        const ParamVector sd = sf.covariance.diagonal().cwiseSqrt();
        ASSERT_GT(sd.minCoeff(), 0) << "a parameter without variance";
        const ParamVector drift = DriftBound(truth, p, s);
        sum_z2[s] += e.cwiseQuotient(sd).cwiseAbs2();
        bias2[s] += drift.cwiseQuotient(sd).cwiseAbs2();
        // Mahalanobis distance; the drift's largest whitened norm over its
        // box |d_i| <= drift_i is at most sum_ij |C^-1_ij| drift_i drift_j.
        const ParamMatrix info = sf.covariance.inverse();
        sum_m2[s] += e.dot(info * e);
        bias_m2[s] += drift.dot(info.cwiseAbs() * drift);
      }
      ++draws;
    }
  }
  for (int s = 0; s < 2; ++s) {
    const std::string name = SensorName(static_cast<Sensor>(s));
    ExpectChiSquareWithin(sum_m2[s], draws * kNumParams, 1.25e-5, min_samples,
                          std::sqrt(bias_m2[s]), name + " Mahalanobis");
    for (int i = 0; i < kNumParams; ++i) {
      ExpectChiSquareWithin(sum_z2[s][i], draws, 1e-6, min_samples, std::sqrt(bias2[s][i]),
                            name + "." + ParamNames()[i]);
    }
  }
}

}  // namespace
}  // namespace chambercal
