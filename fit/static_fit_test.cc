#include "fit/static_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/error.h"
#include "core/pose_plan.h"

namespace chambercal {
namespace {

constexpr double kG = 9.80665;

SensorParams TruthAccel() {
  SensorParams p;
  p.k = Eigen::Vector3d(26.3, 25.9, 26.1);
  p.b = Eigen::Vector3d(4.0, -3.0, 9.0);
  p.alpha << 0.004, -0.006, 0.003, 0.008, -0.002, 0.005;
  return p;
}

// Pose means drawn from the model with white noise of per-sample std `sigma`
// (counts) and n samples per pose: the mean's noise is sigma / sqrt(n).
std::vector<PoseObservation> Observe(const SensorParams& truth, const PosePlan& plan, double sigma,
                                     int n, std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0, 1);
  std::vector<PoseObservation> out;
  for (const Pose& pose : plan.poses) {
    PoseObservation o;
    o.pose = pose.id;
    o.s_true_si = kG * pose.up;
    o.mean = truth.Predict(o.s_true_si);
    for (int i = 0; i < 3; ++i) o.mean[i] += sigma / std::sqrt(n) * normal(rng);
    o.sample_cov = sigma * sigma * Eigen::Matrix3d::Identity();
    o.n_samples = n;
    o.train = pose.id % 2 == 0;
    out.push_back(o);
  }
  return out;
}

TEST(StaticFit, RecoversExactParameters) {
  std::mt19937_64 rng(1);
  const SensorParams truth = TruthAccel();
  const auto obs = Observe(truth, DefaultPosePlan(100), 0.0, 100, rng);
  StaticFitOptions o;
  const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_TRUE(r.fit.converged) << r.solver.BriefReport();
  EXPECT_LT((r.fit.params - truth.ToVector()).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_EQ(r.dof, 3 * 14 - 12);
  EXPECT_LT(r.fit.rms_test_si, 1e-9);
}

// Monte-Carlo: the reported standard deviations must match the spread of the
// estimates over repeated noise draws. With 400 trials the relative standard
// error of an empirical std is 1/sqrt(2*400) = 3.5 %, so 15 % is > 4 sigma.
TEST(StaticFit, ReportedStdMatchesMonteCarloSpread) {
  std::mt19937_64 rng(7);
  const SensorParams truth = TruthAccel();
  const PosePlan plan = DefaultPosePlan(100);
  const int trials = 400;
  ParamVector sum_sq = ParamVector::Zero();
  ParamMatrix reported = ParamMatrix::Zero();
  StaticFitOptions o;
  o.variance_floor = 0;
  for (int t = 0; t < trials; ++t) {
    const auto obs = Observe(truth, plan, 0.8, 200, rng);
    const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
    ASSERT_TRUE(r.fit.converged);
    const ParamVector e = r.fit.params - truth.ToVector();
    sum_sq += e.cwiseAbs2();
    reported += r.fit.covariance;
  }
  const ParamVector empirical = (sum_sq / trials).cwiseSqrt();
  const ParamVector predicted = (reported.diagonal() / trials).cwiseSqrt();
  for (int i = 0; i < kNumParams; ++i) {
    EXPECT_NEAR(empirical[i] / predicted[i], 1.0, 0.15) << ParamNames()[i];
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
  const auto obs = Observe(TruthAccel(), plan, 0.5, 100, rng);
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
  const auto obs = Observe(TruthAccel(), plan, 0.5, 100, rng);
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
  auto obs = Observe(TruthAccel(), plan, 0.5, 100, rng);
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
// an outlier; with a Huber loss its weight drops and the estimate stays within
// 4 reported sigma of the truth, plain least squares does not.
TEST(StaticFit, RobustLossDownweightsAnOutlierPose) {
  std::mt19937_64 rng(12);
  const SensorParams truth = TruthAccel();
  auto obs = Observe(truth, DefaultPosePlan(100), 0.8, 200, rng);
  obs[4].mean += Eigen::Vector3d(40 * 0.8 / std::sqrt(200.0), 0, 0);  // pose 4 trains
  StaticFitOptions o;
  o.variance_floor = 0;
  const StaticFitResult plain = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
  o.robust.type = RobustLossOptions::Type::kHuber;
  const StaticFitResult robust = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
  EXPECT_EQ(plain.fit.outliers, std::vector<int>{4});
  EXPECT_EQ(robust.fit.outliers, std::vector<int>{4});
  EXPECT_LT(robust.fit.residuals[4].weight, 0.2);
  EXPECT_GT(robust.fit.robust_iterations, 1);
  double worst_plain = 0, worst_robust = 0;
  for (int i = 0; i < kNumParams; ++i) {
    const double sd = std::sqrt(robust.fit.covariance(i, i));
    worst_plain = std::max(worst_plain, std::abs(plain.fit.params[i] - truth.ToVector()[i]) / sd);
    worst_robust =
        std::max(worst_robust, std::abs(robust.fit.params[i] - truth.ToVector()[i]) / sd);
  }
  EXPECT_LT(worst_robust, 4.0);
  EXPECT_GT(worst_plain, 4.0);
  // Residuals in physical units: mg for the accelerometer.
  EXPECT_EQ(robust.fit.residual_unit, "mg");
  EXPECT_NEAR(robust.fit.residuals[0].residual[0],
              robust.fit.residuals[0].residual_si[0] * 1000 / 9.80665, 1e-9);
}

TEST(StaticFit, DerivativeCheckPassesOnTheModel) {
  std::mt19937_64 rng(3);
  const auto obs = Observe(TruthAccel(), DefaultPosePlan(100), 0.8, 200, rng);
  StaticFitOptions o;
  o.solver.check_derivatives = true;
  const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(r.solver.derivative_check_errors, 0);
}

}  // namespace
}  // namespace chambercal
