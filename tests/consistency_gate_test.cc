// The consistency gate through the command line: rig effects the calibration
// model does not have (lever arm, gyroscope g-sensitivity, clipping) and a
// mislabelled pose make fit mark the plateau "inconsistent", thermal refuse
// it and the datasheet fail it as a data / model problem; clean data pass.
//
// Every sweep is one plateau at 25 degC of the default 27-pose plan (14
// training poses: chi2 has 3 x 14 - 12 = 30 dof), 100 Hz, 4 s holds (400
// samples a pose). A correct fit passes the gate with probability 1 - 1e-6
// per sensor (fit/consistency.h). For an effect that moves the pose means by
// delta, chi2 = |P (delta + n)|^2 with P the projection onto the residual
// space and n the whitened noise, so chi2 >= (|P delta| + z)^2 with z ~ N(0,
// 1); the gate's threshold for 30 dof is chi2 = 80 (p = 1e-6). Each test
// below bounds |P delta|^2 from below by poses with the same model input
// (their differences are orthogonal to the model's columns) and so bounds the
// chance that the gate stays silent.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/artifacts.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

// simulate (with `effect` flags) -> ingest (with `ingest_flags`) -> fit (with
// `fit_flags`) in `tmp`; returns fit.json.
FitArtifact SimulateAndFit(const TempDir& tmp, const std::string& effect,
                           const std::string& ingest_flags = "", const std::string& fit_flags = "",
                           int seed = 5) {
  // The paper's split: the derivations below count its 14 training poses.
  const CommandResult r = testing::OnePlateauSweep(tmp.path().string(), seed, effect,
                                                   "--split even-odd " + fit_flags, ingest_flags);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return ReadFit(tmp.File("fit.json"));
}

// thermal refuses the fit (exit 3, naming the gate and the override); with
// --accept-inconsistent it writes a model, and the report FAILs the unit on
// the data / model consistency check.
void ExpectRefusedAndFailed(const TempDir& tmp) {
  const std::string d = tmp.path().string();
  const CommandResult refused =
      RunChambercal("thermal " + d + "/fit.json --constant -o " + d + "/model.json");
  EXPECT_EQ(refused.exit_code, 3) << refused.err;
  EXPECT_NE(refused.err.find("inconsistent"), std::string::npos) << refused.err;
  EXPECT_NE(refused.err.find("--accept-inconsistent"), std::string::npos) << refused.err;
  const CommandResult accepted = RunChambercal("thermal " + d +
                                               "/fit.json --constant --accept-inconsistent -o " +
                                               d + "/model.json");
  ASSERT_EQ(accepted.exit_code, 0) << accepted.err;
  const CommandResult report = RunChambercal("report --no-pdf --plateaus " + d +
                                             "/plateaus.json --fit " + d + "/fit.json --model " +
                                             d + "/model.json -o " + d + "/report");
  ASSERT_EQ(report.exit_code, 0) << report.err;
  EXPECT_NE(report.err.find(": FAIL"), std::string::npos) << report.err;
  const std::string html = testing::Slurp(d + "/report/index.html");
  EXPECT_NE(html.find("Data / model consistency"), std::string::npos);
  EXPECT_NE(html.find("data / model consistency failed"), std::string::npos);
}

const SensorFit& Of(const FitArtifact& fit, Sensor s) {
  return fit.plateaus.at(0).sensor[static_cast<int>(s)];
}

// Clean data: both sensors consistent (false alarm <= 2e-6), thermal accepts.
TEST(ConsistencyGate, CleanSweepPassesAndThermalAccepts) {
  TempDir tmp;
  const FitArtifact fit = SimulateAndFit(tmp, "");
  ASSERT_EQ(fit.plateaus.size(), 1u);
  for (Sensor s : kSensors) {
    EXPECT_EQ(Of(fit, s).status, "converged") << ConsistencyText(Of(fit, s));
    EXPECT_GE(Of(fit, s).p_value, 1e-6);
    EXPECT_FALSE(Of(fit, s).worst_poses.empty());
  }
  const std::string d = tmp.path().string();
  const CommandResult thermal =
      RunChambercal("thermal " + d + "/fit.json --constant -o " + d + "/model.json");
  EXPECT_EQ(thermal.exit_code, 0) << thermal.err;
}

// Lever arm r = (3, 2, 1) cm (|r| = 3.7 cm): a pose spinning at 100 deg/s
// adds omega x (omega x r), up to |(0.091, 0.061, 0)| = 0.11 m/s^2 = 2.9
// counts about z, against a pose-mean noise of sqrt(0.74^2 + 1/12) / 20 =
// 0.039 counts. Training poses 4 and 10 have the same input (+z up, only 10
// spins), so |P delta|^2 >= (2.9 / 0.039)^2 / 2 = 2700: chi2 >= (52 + z)^2 <
// 80 needs z < -43. With the lever arm ignored (the paper's model):
TEST(ConsistencyGate, LeverArmTripsTheAccelerometer) {
  TempDir tmp;
  const FitArtifact fit = SimulateAndFit(tmp, "--lever-arm-m 0.03,0.02,0.01", "", "--lever-arm ignore");
  EXPECT_EQ(Of(fit, Sensor::kAccel).lever_arm.use, LeverArmUse::kIgnored);
  EXPECT_EQ(Of(fit, Sensor::kAccel).status, kStatusInconsistent);
  EXPECT_LT(Of(fit, Sensor::kAccel).p_value, 1e-6);
  ExpectRefusedAndFailed(tmp);
}

// The same sweep with the lever arm estimated (the default: the training
// spins 6, 8, 10 and 20, 22, 24 turn about six axes): the fit is consistent (false
// failure 1e-6, chi2 on 3 x 14 - 15 = 27 dof), each component of r is within
// 5 of its sigmas of the truth (the estimate is unbiased and Gaussian to
// first order: false failure 3 x 5.7e-7), and thermal carries r into
// model.json with the same bound.
TEST(ConsistencyGate, LeverArmEstimatedIsConsistent) {
  TempDir tmp;
  const FitArtifact fit = SimulateAndFit(tmp, "--lever-arm-m 0.03,0.02,0.01");
  const SensorFit& accel = Of(fit, Sensor::kAccel);
  ASSERT_EQ(accel.lever_arm.use, LeverArmUse::kEstimated);
  EXPECT_EQ(accel.lever_arm.spinning_poses, 12);
  EXPECT_EQ(accel.status, "converged") << ConsistencyText(accel);
  EXPECT_GE(accel.p_value, 1e-6);
  EXPECT_EQ(accel.dof, 27);
  const Eigen::Vector3d truth(0.03, 0.02, 0.01);
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(accel.lever_arm.r_m[i] - truth[i]),
              5 * std::sqrt(accel.lever_arm.covariance(i, i)))
        << i;
  }
  const std::string d = tmp.path().string();
  const CommandResult thermal =
      RunChambercal("thermal " + d + "/fit.json --constant -o " + d + "/model.json");
  ASSERT_EQ(thermal.exit_code, 0) << thermal.err;
  EXPECT_NE(thermal.err.find("lever arm r = ("), std::string::npos) << thermal.err;
  const ThermalModel model = ReadModel(tmp.File("model.json"));
  ASSERT_TRUE(model.lever_arm.has_value());
  EXPECT_EQ(model.lever_arm->plateaus, 1);
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(model.lever_arm->r_m[i] - truth[i]),
              5 * std::sqrt(model.lever_arm->covariance(i, i)));
  }
}

// K_g = 0.1 (deg/s)/g on the diagonal: every static pose reads 0.1 deg/s
// times its up vector, against a pose-mean noise of 0.3 / 20 = 0.015 deg/s
// (6.7 sigma). The 8 static training poses share the input zero rate, so
// |P delta|^2 >= 6.7^2 sum_i |up_i - mean up|^2 = 44 x 5.43 = 241:
// chi2 < 80 needs z < -(15.5 - 8.9) = -6.6 (probability 2e-11). With K_g
// left out of the model (the paper's 12 parameters):
TEST(ConsistencyGate, GSensitivityTripsTheGyroscope) {
  TempDir tmp;
  const FitArtifact fit =
      SimulateAndFit(tmp, "--g-sensitivity-dps-per-g 0.1", "", "--no-g-sensitivity");
  // fit.json carries g_sensitivity only when estimated.
  EXPECT_NE(Of(fit, Sensor::kGyro).g_sensitivity.use, GSensitivityUse::kEstimated);
  EXPECT_EQ(Of(fit, Sensor::kGyro).status, kStatusInconsistent);
  EXPECT_LT(Of(fit, Sensor::kGyro).p_value, 1e-6);
  ExpectRefusedAndFailed(tmp);
}

// The same sweep with K_g estimated (the default: the 8 static training
// poses' up vectors span 3-D): the gyroscope is consistent (false failure
// 1e-6, chi2 on 3 x 14 - 21 = 21 dof), and each of K_g's 9 entries and the
// 12 parameters is within 4.6 of its sigmas of the truth (the estimate is
// unbiased and Gaussian to first order: false failure 21 x 4.2e-6 = 8.8e-5;
// with the gate's, < 1e-4). The simulator applies K_g at the gyroscope's
// input, so the truth in output units is K inv(T) K_g,in.
TEST(ConsistencyGate, GSensitivityEstimatedIsConsistent) {
  TempDir tmp;
  const FitArtifact fit = SimulateAndFit(tmp, "--g-sensitivity-dps-per-g 0.1");
  const SensorFit& gyro = Of(fit, Sensor::kGyro);
  ASSERT_EQ(gyro.g_sensitivity.use, GSensitivityUse::kEstimated);
  EXPECT_EQ(gyro.status, "converged") << ConsistencyText(gyro);
  EXPECT_GE(gyro.p_value, 1e-6);
  EXPECT_EQ(gyro.dof, 21);
  const TruthArtifact truth = ReadTruth(tmp.File("sim/truth.json"));
  const SensorParams want = truth.Evaluate(Sensor::kGyro, fit.plateaus[0].temp_c);
  constexpr double kRadPerSPerDegPerSPerG = 3.14159265358979323846 / 180.0 / 9.80665;
  const Eigen::Matrix3d k_g = want.M() * (0.1 * kRadPerSPerDegPerSPerG);
  for (int i = 0; i < kNumGSensitivity; ++i) {
    EXPECT_LT(std::abs(gyro.g_sensitivity.k_g(i / 3, i % 3) - k_g(i / 3, i % 3)),
              4.6 * std::sqrt(gyro.g_sensitivity.covariance(i, i)))
        << GSensitivityNames()[i];
  }
  const ParamVector theta = want.ToVector();
  for (int i = 0; i < kNumParams; ++i) {
    EXPECT_LT(std::abs(gyro.params[i] - theta[i]), 4.6 * std::sqrt(gyro.covariance(i, i)))
        << ParamNames()[i];
  }
  // thermal carries K_g into model.json: a constant model of one plateau is
  // that plateau's K_g with its sigma (the same events as above), and so is
  // the joint refinement's, which refines K_g (one plateau: the plateau
  // fit's problem on the same training poses).
  const std::string d = tmp.path().string();
  for (const std::string& flags : {std::string(), " --joint --plateaus " + d + "/plateaus.json"}) {
    const CommandResult thermal =
        RunChambercal("thermal " + d + "/fit.json --constant" + flags + " -o " + d + "/model.json");
    ASSERT_EQ(thermal.exit_code, 0) << thermal.err;
    EXPECT_NE(thermal.err.find("gyro g-sensitivity from 1 plateaus"), std::string::npos)
        << thermal.err;
    const ThermalModel model = ReadModel(tmp.File("model.json"));
    ASSERT_TRUE(model.g_sensitivity.has_value());
    const Eigen::Matrix3d modelled = model.GSensitivityAt(fit.plateaus[0].temp_c);
    for (int i = 0; i < kNumGSensitivity; ++i) {
      EXPECT_LT(std::abs(modelled(i / 3, i % 3) - k_g(i / 3, i % 3)),
                4.6 * (*model.g_sensitivity)[i].StdDev(0))
          << GSensitivityNames()[i] << flags;
    }
  }
}

// Clipping at 28750 counts (the ITG-3200's 2000 deg/s, inside its 16-bit
// register): at 2100 deg/s the face spins read 28750 instead of 14.375 x
// 2100 x (1 +- 0.02) + b >= 29500 counts, while the edge spins (1485 deg/s
// per axis) are not clipped. Poses 6 (+x spin), 20 and 22 (x, y and x, z
// edges) and the zero-rate poses over-determine the x axis' 4 parameters;
// the clipped pose is > 700 counts (3000 sigma of 0.22 counts) off any line
// through the others. The worst pose named must be a clipped one. Ingest's
// clip detection, which leaves those poses out, is switched off.
TEST(ConsistencyGate, ClippingTripsTheGyroscopeAndNamesTheClippedPose) {
  TempDir tmp;
  const FitArtifact fit =
      SimulateAndFit(tmp, "--rate-table-dps 2100 --gyro-clip-counts 28750", "--no-clip-detect");
  const SensorFit& g = Of(fit, Sensor::kGyro);
  EXPECT_EQ(g.status, kStatusInconsistent);
  ASSERT_FALSE(g.worst_poses.empty());
  const int worst = g.worst_poses[0].pose;
  EXPECT_TRUE(worst >= 6 && worst <= 11) << ConsistencyText(g);  // the face spins
  ExpectRefusedAndFailed(tmp);
}

// Pose 5 (-z up, at rest) written as pose 8 (+y up, 100 deg/s): the
// accelerometer mean is off by |g (-z - y)| = 362 counts, the gyroscope's by
// 100 deg/s = 1437 counts, from a second run labelled 8 (a training pose):
// the two runs of pose 8 have the same input, so |P delta|^2 >= (362 /
// 0.039)^2 / 2 ~ 4e7. Ingest's pose-label check, which leaves the run out,
// is switched off.
TEST(ConsistencyGate, MislabelledPoseTripsBothSensors) {
  TempDir tmp;
  const FitArtifact fit = SimulateAndFit(tmp, "--mislabel 0,5,8", "--no-pose-check");
  for (Sensor s : kSensors) {
    EXPECT_EQ(Of(fit, s).status, kStatusInconsistent) << SensorName(s);
    ASSERT_FALSE(Of(fit, s).worst_poses.empty());
    EXPECT_EQ(Of(fit, s).worst_poses[0].pose, 8) << ConsistencyText(Of(fit, s));
  }
  ExpectRefusedAndFailed(tmp);
}

}  // namespace
}  // namespace chambercal
