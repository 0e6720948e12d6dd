#include "fit/static_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/error.h"
#include "core/pose_plan.h"
#include "fit/robust_loss.h"
#include "fit/testing/synthetic.h"
#include "tests/stat_util.h"

namespace chambercal {
namespace {


TEST(StaticFit, RecoversExactParameters) {
  std::mt19937_64 rng(1);
  const SensorParams truth = testing::ExampleAccel();
  const auto obs = testing::ObservePoses(truth, DefaultPosePlan(100), 0.0, 100, rng);
  StaticFitOptions o;
  const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_TRUE(r.fit.converged) << r.solver.BriefReport();
  EXPECT_LT((r.fit.params - truth.ToVector()).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_EQ(r.dof, 3 * 14 - 12);
  EXPECT_LT(r.fit.rms_test_si, 1e-9);
}

// Monte-Carlo: the reported covariance C must match the spread of the
// estimates over repeated noise draws. The noise is Gaussian with the exact
// sample covariance given to the fit, and the model is nearly linear at this
// noise (pose-mean noise / signal = 0.06 / 255 counts), so per trial
// e_i / sd_i ~ N(0, 1) and e^T C^-1 e ~ chi2_12 to well within the margins
// below. Over 400 trials: per parameter sum (e_i / sd_i)^2 ~ chi2_400, pooled
// sum e^T C^-1 e ~ chi2_4800. False-failure budget 1e-4: 12 parameters x 2
// tails x 2e-6 plus 2 tails x 2.6e-5. Power: the pooled check fails a
// covariance 9 % too small or large half the time, each per-parameter
// check a single variance off by 40 %.
TEST(StaticFit, ReportedStdMatchesMonteCarloSpread) {
  std::mt19937_64 rng(testing::TestSeed(7));
  const SensorParams truth = testing::ExampleAccel();
  const PosePlan plan = DefaultPosePlan(100);
  const int trials = 400;
  ParamVector sum_z2 = ParamVector::Zero();
  double sum_m2 = 0;
  StaticFitOptions o;
  o.variance_floor = 0;
  for (int t = 0; t < trials; ++t) {
    const auto obs = testing::ObservePoses(truth, plan, 0.8, 200, rng);
    const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
    ASSERT_TRUE(r.fit.converged);
    const ParamVector e = r.fit.params - truth.ToVector();
    sum_z2 += e.cwiseAbs2().cwiseQuotient(r.fit.covariance.diagonal());
    sum_m2 += e.dot(r.fit.covariance.ldlt().solve(e));
  }
  const double pooled = trials * kNumParams;
  EXPECT_GT(sum_m2, testing::ChiSquareLowerQuantile(2.6e-5, pooled)) << sum_m2 / pooled;
  EXPECT_LT(sum_m2, testing::ChiSquareUpperQuantile(2.6e-5, pooled)) << sum_m2 / pooled;
  for (int i = 0; i < kNumParams; ++i) {
    EXPECT_GT(sum_z2[i], testing::ChiSquareLowerQuantile(2e-6, trials)) << ParamNames()[i];
    EXPECT_LT(sum_z2[i], testing::ChiSquareUpperQuantile(2e-6, trials)) << ParamNames()[i];
  }
}

TEST(StaticFit, RefusesCoplanarPosesNamingParameters) {
  std::mt19937_64 rng(1);
  PosePlan plan;
  for (int i = 0; i < 8; ++i) {
    Pose p;
    p.id = 2 * i;
    const double a = 0.7 * i;
    p.up = Eigen::Vector3d(std::cos(a), std::sin(a), 0);
    plan.poses.push_back(p);
  }
  const auto obs = testing::ObservePoses(testing::ExampleAccel(), plan, 0.5, 100, rng);
  try {
    FitStaticSensor(StaticFitOptions{}, Sensor::kAccel, obs, std::nullopt, std::nullopt);
    FAIL() << "expected an observability error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kNumerical);
    const std::string what = e.what();
    EXPECT_NE(what.find("one plane"), std::string::npos) << what;
    EXPECT_NE(what.find("k_z"), std::string::npos) << what;
    EXPECT_NE(what.find("normal +z"), std::string::npos) << what;
  }
}

TEST(StaticFit, RefusesTooFewPoses) {
  std::mt19937_64 rng(1);
  PosePlan plan = DefaultPosePlan(100);
  plan.poses.resize(5);  // ids 0..4: three training poses
  const auto obs = testing::ObservePoses(testing::ExampleAccel(), plan, 0.5, 100, rng);
  try {
    FitStaticSensor(StaticFitOptions{}, Sensor::kAccel, obs, std::nullopt, std::nullopt);
    FAIL() << "expected an observability error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kNumerical);
    const std::string what = e.what();
    EXPECT_NE(what.find("3 training poses cannot determine 12 parameters"), std::string::npos)
        << what;
    EXPECT_NE(what.find("add poses"), std::string::npos) << what;
  }
}

// Six face poses of which the even/odd split trains on three (+x, +y, +z up):
// refused the same way, before any solve.
TEST(StaticFit, RefusesSixPosesWithTheDefaultSplit) {
  std::mt19937_64 rng(2);
  PosePlan plan = DefaultPosePlan(100);
  plan.poses.resize(6);
  auto obs = testing::ObservePoses(testing::ExampleAccel(), plan, 0.5, 100, rng);
  for (auto& o : obs) o.train = o.pose % 2 == 0;
  try {
    FitStaticSensor(StaticFitOptions{}, Sensor::kAccel, obs, std::nullopt, std::nullopt);
    FAIL() << "expected an observability error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kNumerical);
    EXPECT_NE(std::string(e.what()).find("training poses cannot determine"), std::string::npos)
        << e.what();
  }
}

// A pose whose mean is off by 40 sigma (a knock during the hold): flagged as
// an outlier; with a Huber loss its weight drops and the estimate stays near
// the truth, plain least squares does not. The outlier's pull is found
// without noise (the same data, noise-free: bias b_i in reported sd); the
// noise adds e_i / sd_i ~ N(0, 1) on top (Huber's influence is constant
// beyond its corner, so the noise acts linearly). Bounds: |z_i| <= |b_i| +
// 4.89 for the robust fit (P(|N(0,1)| > 4.89) = 1e-6, x 12 parameters); the
// plain fit's most pulled parameter has |b| >= 4 + 4.75 (about 11.6), so its
// error exceeds 4 sd unless the noise cancels 4.75 sd of it (P = 1e-6).
// The inlier poses' rho exceed the 5-sigma outlier threshold with P(chi2_3
// > 75) = 5e-16 each, beyond the pull they get from the outlier (checked
// without noise).
TEST(StaticFit, RobustLossDownweightsAnOutlierPose) {
  const SensorParams truth = testing::ExampleAccel();
  const double sigma = 0.8, knock = 40 * sigma / std::sqrt(200.0);
  std::mt19937_64 rng(testing::TestSeed(12));
  auto clean = testing::ObservePoses(truth, DefaultPosePlan(100), 0.0, 200, rng);
  for (auto& c : clean) c.sample_cov = sigma * sigma * Eigen::Matrix3d::Identity();
  auto obs = testing::ObservePoses(truth, DefaultPosePlan(100), sigma, 200, rng);
  clean[4].mean += Eigen::Vector3d(knock, 0, 0);  // pose 4 trains
  obs[4].mean += Eigen::Vector3d(knock, 0, 0);
  StaticFitOptions o;
  o.variance_floor = 0;
  const StaticFitResult plain = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
  const StaticFitResult plain0 = FitStaticSensor(o, Sensor::kAccel, clean, truth, std::nullopt);
  o.robust.type = RobustLossOptions::Type::kHuber;
  const StaticFitResult robust = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
  const StaticFitResult robust0 = FitStaticSensor(o, Sensor::kAccel, clean, truth, std::nullopt);
  EXPECT_EQ(plain0.fit.outliers, std::vector<int>{4});
  EXPECT_EQ(robust0.fit.outliers, std::vector<int>{4});
  EXPECT_EQ(plain.fit.outliers, std::vector<int>{4});
  EXPECT_EQ(robust.fit.outliers, std::vector<int>{4});
  // The knock's Huber weight c / (rho / s): without noise rho0; the noise
  // moves the pose's rho by at most 2 x 3.2 (its own whitened noise and the
  // fit's prediction there, whose covariance is at most the noise's: each
  // sqrt(30.7 / 3), the 1e-6 quantile of chi2_3), and the residual scale s
  // stays below 2 (it needs 7 of 14 inlier rho above 1.78: P ~ 1e-8).
  const double rho0 = robust0.fit.residuals[4].rho;
  EXPECT_LT(robust.fit.residuals[4].weight, RobustWeight(o.robust, (rho0 - 6.4) / 2));
  EXPECT_LT(robust0.fit.residuals[4].weight, 0.2);
  EXPECT_GT(robust.fit.robust_iterations, 1);
  double pull_plain = 0, worst_plain = 0;
  for (int i = 0; i < kNumParams; ++i) {
    const double sd = std::sqrt(robust.fit.covariance(i, i));
    const double bias = std::abs(robust0.fit.params[i] - truth.ToVector()[i]) / sd;
    EXPECT_LT(std::abs(robust.fit.params[i] - truth.ToVector()[i]) / sd, bias + 4.89)
        << ParamNames()[i];
    const double b_plain = std::abs(plain0.fit.params[i] - truth.ToVector()[i]) / sd;
    if (b_plain > pull_plain) {
      pull_plain = b_plain;
      worst_plain = std::abs(plain.fit.params[i] - truth.ToVector()[i]) / sd;
    }
  }
  ASSERT_GT(pull_plain, 4 + 4.75) << "the knock is too small to tell the fits apart";
  EXPECT_GT(worst_plain, 4.0);
  // Residuals in physical units: mg for the accelerometer.
  EXPECT_EQ(robust.fit.residual_unit, "mg");
  EXPECT_NEAR(robust.fit.residuals[0].residual[0],
              robust.fit.residuals[0].residual_si[0] * 1000 / 9.80665, 1e-9);
}

TEST(StaticFit, DerivativeCheckPassesOnTheModel) {
  std::mt19937_64 rng(3);
  const auto obs = testing::ObservePoses(testing::ExampleAccel(), DefaultPosePlan(100), 0.8, 200, rng);
  StaticFitOptions o;
  o.solver.check_derivatives = true;
  const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(r.solver.derivative_check_errors, 0);
}

// The closed-form leave-one-out error is the refit's: for each training pose,
// the fit without it predicts it with error y_i - f_-i(s_i); taken to SI
// through the full fit's inv(M) as the closed form does, the RMS over the
// poses must equal rms_cv_si. The model is affine in (M, b), so the identity
// is exact; the margin covers the solver's tolerance.
TEST(StaticFit, LeaveOneOutErrorEqualsTheRefits) {
  std::mt19937_64 rng(testing::TestSeed(11));
  const SensorParams truth = testing::ExampleAccel();
  std::vector<PoseObservation> obs = testing::ObservePoses(truth, DefaultPosePlan(100), 2.0, 400, rng);
  for (PoseObservation& o : obs) o.train = true;
  StaticFitOptions o;
  o.variance_floor = 0;
  const StaticFitResult full = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
  ASSERT_TRUE(full.fit.converged);
  ASSERT_GT(full.fit.rms_cv_si, 0);
  const Eigen::Matrix3d inv_m = SensorParams::FromVector(full.fit.params).M().inverse();
  double sum_sq = 0;
  for (size_t i = 0; i < obs.size(); ++i) {
    std::vector<PoseObservation> rest = obs;
    rest[i].train = false;
    const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, rest, truth, std::nullopt);
    ASSERT_TRUE(r.fit.converged);
    const Eigen::Vector3d pred = SensorParams::FromVector(r.fit.params).Predict(obs[i].s_true_si);
    sum_sq += (inv_m * (obs[i].mean - pred)).squaredNorm();
  }
  const double rms = std::sqrt(sum_sq / (3.0 * static_cast<double>(obs.size())));
  EXPECT_NEAR(full.fit.rms_cv_si / rms, 1.0, 1e-5);
  // The display unit follows the residuals' (mg).
  EXPECT_NEAR(full.fit.rms_cv / full.fit.rms_cv_si, full.fit.rms_train / full.fit.rms_train_si,
              1e-9 * full.fit.rms_cv / full.fit.rms_cv_si);
}

// The leave-one-out mean square error is unbiased for the one the noise
// model predicts: per trial R = sum_i |e_i|^2 / E[sum_i |e_i|^2] has mean 1
// (Gaussian noise with the covariance given to the fit, affine model). Each
// |e_i|^2 is a Gaussian quadratic form, Var <= 2 E^2, so Var(R) <= 2 by
// Cauchy-Schwarz over the poses; the mean of 400 trials then has standard
// deviation <= 0.071, and |mean - 1| > 0.35 (4.9 sd) has probability below
// 1e-5 by the central limit theorem (the mean of 400 independent draws).
TEST(StaticFit, LeaveOneOutErrorMatchesItsPrediction) {
  std::mt19937_64 rng(testing::TestSeed(12));
  const SensorParams truth = testing::ExampleAccel();
  const PosePlan plan = DefaultPosePlan(100);
  StaticFitOptions o;
  o.variance_floor = 0;
  const int trials = 400;
  double sum_r = 0;
  for (int t = 0; t < trials; ++t) {
    std::vector<PoseObservation> obs = testing::ObservePoses(truth, plan, 0.8, 200, rng);
    for (PoseObservation& p : obs) p.train = true;
    const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
    ASSERT_TRUE(r.fit.converged);
    sum_r += std::pow(r.fit.rms_cv_si / r.fit.rms_cv_expected_si, 2);
  }
  EXPECT_NEAR(sum_r / trials, 1.0, 0.35);
}

// Four training poses determine the 12 parameters exactly: each is
// indispensable (leverage 1), so there is no leave-one-out error, and it is
// not written (rather than a non-finite number).
TEST(StaticFit, NoLeaveOneOutErrorWhenEveryPoseIsIndispensable) {
  std::mt19937_64 rng(1);
  PosePlan plan;
  const Eigen::Vector3d ups[4] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {-1, 0, 0}};
  for (int i = 0; i < 4; ++i) {
    Pose p;
    p.id = 2 * i;
    p.up = ups[i];
    plan.poses.push_back(p);
  }
  const auto obs = testing::ObservePoses(testing::ExampleAccel(), plan, 0.5, 100, rng);
  const StaticFitResult r =
      FitStaticSensor(StaticFitOptions{}, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(r.dof, 0);
  EXPECT_EQ(r.fit.rms_cv_si, -1);
  EXPECT_EQ(r.fit.rms_cv_expected_si, -1);
}

// The lever arm r of a rate table: without noise the fit recovers r and
// the 12 parameters exactly, and the spinning poses carry no residual.
TEST(StaticFit, LeverArmRecoveredExactly) {
  std::mt19937_64 rng(1);
  const SensorParams truth = testing::ExampleAccel();
  const Eigen::Vector3d r(0.03, 0.02, 0.01);
  const auto obs = testing::ObservePoses(truth, DefaultPosePlan(200), 0.0, 100, rng, r);
  const StaticFitResult fit =
      FitStaticSensor(StaticFitOptions{}, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  ASSERT_EQ(fit.fit.lever_arm.use, LeverArmUse::kEstimated);
  EXPECT_EQ(fit.fit.lever_arm.spinning_poses, 12);
  EXPECT_LT((fit.fit.lever_arm.r_m - r).norm(), 1e-9);
  EXPECT_LT((fit.fit.params - truth.ToVector()).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_EQ(fit.dof, 3 * 14 - 15);
  EXPECT_LT(fit.fit.rms_train_si, 1e-9);
  EXPECT_LT(fit.fit.rms_test_si, 1e-9);
  // Ignored, the centripetal term is a residual of the spinning poses.
  StaticFitOptions ignore;
  ignore.lever_arm = StaticFitOptions::LeverArm::kIgnore;
  const StaticFitResult biased =
      FitStaticSensor(ignore, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(biased.fit.lever_arm.use, LeverArmUse::kIgnored);
  EXPECT_GT(biased.fit.rms_train_si, 0.01);
}

// Monte-Carlo of the lever arm's reported sigma (as ReportedStdMatchesMonte-
// CarloSpread): per component sum (e_i / sd_i)^2 over 400 trials ~ chi2_400;
// false-failure budget 3 components x 2 tails x 2e-6. The 12 parameters'
// marginal covariance (r a nuisance parameter) passes the pooled check of
// that test with its 2 x 2.6e-5.
TEST(StaticFit, LeverArmStdMatchesMonteCarloSpread) {
  std::mt19937_64 rng(testing::TestSeed(11));
  const SensorParams truth = testing::ExampleAccel();
  const Eigen::Vector3d r(0.03, 0.02, 0.01);
  const PosePlan plan = DefaultPosePlan(200);
  const int trials = 400;
  Eigen::Vector3d sum_z2 = Eigen::Vector3d::Zero();
  double sum_m2 = 0;
  StaticFitOptions o;
  o.variance_floor = 0;
  for (int t = 0; t < trials; ++t) {
    const auto obs = testing::ObservePoses(truth, plan, 0.8, 200, rng, r);
    const StaticFitResult fit = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
    ASSERT_EQ(fit.fit.lever_arm.use, LeverArmUse::kEstimated);
    const Eigen::Vector3d e = fit.fit.lever_arm.r_m - r;
    sum_z2 += e.cwiseAbs2().cwiseQuotient(fit.fit.lever_arm.covariance.diagonal());
    const ParamVector ep = fit.fit.params - truth.ToVector();
    sum_m2 += ep.dot(fit.fit.covariance.ldlt().solve(ep));
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(sum_z2[i], testing::ChiSquareLowerQuantile(2e-6, trials)) << i;
    EXPECT_LT(sum_z2[i], testing::ChiSquareUpperQuantile(2e-6, trials)) << i;
  }
  const double pooled = trials * kNumParams;
  EXPECT_GT(sum_m2, testing::ChiSquareLowerQuantile(2.6e-5, pooled)) << sum_m2 / pooled;
  EXPECT_LT(sum_m2, testing::ChiSquareUpperQuantile(2.6e-5, pooled)) << sum_m2 / pooled;
}

// Spins about z only do not determine r_z ([w]x^2 has no component along w):
// kAuto leaves the spinning poses out, kEstimate refuses, naming the remedy.
TEST(StaticFit, LeverArmNotDeterminedBySpinsAboutOneAxis) {
  std::mt19937_64 rng(1);
  PosePlan plan;
  for (const Pose& p : DefaultPosePlan(200).poses) {
    if (p.rate_dps.head<2>().isZero(0.0)) plan.poses.push_back(p);
  }
  const auto obs = testing::ObservePoses(testing::ExampleAccel(), plan, 0.5, 100, rng,
                                         Eigen::Vector3d(0.03, 0.02, 0.01));
  int spinning = 0;
  for (const auto& p : obs) spinning += p.Spinning() ? 1 : 0;
  ASSERT_GT(spinning, 0);
  const StaticFitResult fit =
      FitStaticSensor(StaticFitOptions{}, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(fit.fit.lever_arm.use, LeverArmUse::kExcluded);
  EXPECT_EQ(fit.fit.lever_arm.spinning_poses, spinning);
  EXPECT_EQ(fit.fit.residuals.size(), obs.size() - static_cast<size_t>(spinning));
  StaticFitOptions estimate;
  estimate.lever_arm = StaticFitOptions::LeverArm::kEstimate;
  try {
    FitStaticSensor(estimate, Sensor::kAccel, obs, std::nullopt, std::nullopt);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("lever arm is not determined"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace chambercal
