#include "fit/g_sensitivity.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/pose_plan.h"
#include "fit/static_fit.h"
#include "tests/stat_util.h"

namespace chambercal {
namespace {

constexpr double kG = 9.80665;

// An ITG-3200-like gyroscope: 14.375 counts per deg/s, offsets of a few
// counts, misalignments of a few mrad.
SensorParams ExampleGyro() {
  SensorParams p;
  p.k = Eigen::Vector3d(823.6, 830.1, 818.4);
  p.b = Eigen::Vector3d(12.0, -7.5, 3.2);
  p.alpha << 0.002, -0.001, 0.003, 0.0015, -0.002, 0.001;
  return p;
}

// K_g of 0.1 (deg/s)/g on the diagonal and 0.02 off it, in counts per m/s^2.
Eigen::Matrix3d ExampleGSensitivity() {
  Eigen::Matrix3d k_g = Eigen::Matrix3d::Constant(0.02);
  k_g.diagonal().setConstant(0.1);
  return k_g * 14.375 / kG;
}

// Gyro pose means of `plan`: y = M omega + K_g g up + b plus white noise of
// per-sample std `sigma` [counts] over n samples; even pose ids train.
std::vector<PoseObservation> ObserveGyro(const SensorParams& truth, const Eigen::Matrix3d& k_g,
                                         const PosePlan& plan, double sigma, int n,
                                         std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0, 1);
  std::vector<PoseObservation> out;
  for (const Pose& pose : plan.poses) {
    PoseObservation o;
    o.pose = pose.id;
    o.s_true_si = pose.rate_dps * (3.14159265358979323846 / 180);
    o.force_si = kG * pose.up;
    o.mean = truth.Predict(o.s_true_si) + k_g * o.force_si;
    for (int i = 0; i < 3; ++i) o.mean[i] += sigma / std::sqrt(n) * normal(rng);
    o.sample_cov = sigma * sigma * Eigen::Matrix3d::Identity();
    o.n_samples = n;
    o.train = pose.id % 2 == 0;
    out.push_back(o);
  }
  return out;
}

// Without noise the fit recovers K_g and the 12 parameters exactly on the
// default plan (8 static training poses, up vectors spanning 3-D); the
// paper's model leaves K_g f in the residuals.
TEST(GSensitivity, RecoveredExactly) {
  std::mt19937_64 rng(1);
  const SensorParams truth = ExampleGyro();
  const Eigen::Matrix3d k_g = ExampleGSensitivity();
  const auto obs = ObserveGyro(truth, k_g, DefaultPosePlan(100), 0.0, 100, rng);
  const StaticFitResult fit =
      FitStaticSensor(StaticFitOptions{}, Sensor::kGyro, obs, std::nullopt, std::nullopt);
  ASSERT_EQ(fit.fit.g_sensitivity.use, GSensitivityUse::kEstimated);
  EXPECT_LT((fit.fit.g_sensitivity.k_g - k_g).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((fit.fit.params - truth.ToVector()).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_EQ(fit.dof, 3 * 14 - 21);
  EXPECT_LT(fit.fit.rms_train_si, 1e-9);
  EXPECT_LT(fit.fit.rms_test_si, 1e-9);
  StaticFitOptions off;
  off.g_sensitivity = StaticFitOptions::GSensitivity::kOff;
  const StaticFitResult biased =
      FitStaticSensor(off, Sensor::kGyro, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(biased.fit.g_sensitivity.use, GSensitivityUse::kOff);
  EXPECT_EQ(biased.dof, 3 * 14 - 12);
  // The static poses' K_g g up is 0.1 deg/s = 1.7e-3 rad/s per axis.
  EXPECT_GT(biased.fit.rms_train_si, 1e-4);
}

// Monte-Carlo of K_g's reported sigma: per entry sum (e_i / sd_i)^2 over 400
// trials ~ chi2_400 (the model is affine in K_g, the noise Gaussian with the
// exact covariance given to the fit); false-failure budget 9 entries x 2
// tails x 2e-6. The 12 parameters' marginal covariance (K_g a nuisance
// parameter): pooled e^T C^-1 e ~ chi2_4800, 2 tails x 2.6e-5. Total 8.8e-5.
TEST(GSensitivity, StdMatchesMonteCarloSpread) {
  std::mt19937_64 rng(testing::TestSeed(12));
  const SensorParams truth = ExampleGyro();
  const Eigen::Matrix3d k_g = ExampleGSensitivity();
  const PosePlan plan = DefaultPosePlan(200);
  const int trials = 400;
  Eigen::Matrix<double, kNumGSensitivity, 1> sum_z2 =
      Eigen::Matrix<double, kNumGSensitivity, 1>::Zero();
  double sum_m2 = 0;
  StaticFitOptions o;
  o.variance_floor = 0;
  for (int t = 0; t < trials; ++t) {
    const auto obs = ObserveGyro(truth, k_g, plan, 3.0, 200, rng);
    const StaticFitResult fit = FitStaticSensor(o, Sensor::kGyro, obs, truth, std::nullopt);
    ASSERT_EQ(fit.fit.g_sensitivity.use, GSensitivityUse::kEstimated);
    for (int i = 0; i < kNumGSensitivity; ++i) {
      const double e = fit.fit.g_sensitivity.k_g(i / 3, i % 3) - k_g(i / 3, i % 3);
      sum_z2[i] += e * e / fit.fit.g_sensitivity.covariance(i, i);
    }
    const ParamVector ep = fit.fit.params - truth.ToVector();
    sum_m2 += ep.dot(fit.fit.covariance.ldlt().solve(ep));
  }
  for (int i = 0; i < kNumGSensitivity; ++i) {
    EXPECT_GT(sum_z2[i], testing::ChiSquareLowerQuantile(2e-6, trials)) << GSensitivityNames()[i];
    EXPECT_LT(sum_z2[i], testing::ChiSquareUpperQuantile(2e-6, trials)) << GSensitivityNames()[i];
  }
  const double pooled = trials * kNumParams;
  EXPECT_GT(sum_m2, testing::ChiSquareLowerQuantile(2.6e-5, pooled)) << sum_m2 / pooled;
  EXPECT_LT(sum_m2, testing::ChiSquareUpperQuantile(2.6e-5, pooled)) << sum_m2 / pooled;
}

// Static poses whose up vectors lie in one plane (here +-x, +-y) do not
// determine K_g's z column: K_g is taken as 0 and the fit has the 12
// parameters' dof. The accelerometer (no specific force on its poses) has
// none to estimate.
TEST(GSensitivity, NotDeterminedByCoplanarUpVectors) {
  std::mt19937_64 rng(1);
  PosePlan plan;
  for (const Pose& p : DefaultPosePlan(200).poses) {
    if (!p.IsStatic() || std::abs(p.up.z()) < 1e-9) plan.poses.push_back(p);
  }
  const auto obs = ObserveGyro(ExampleGyro(), ExampleGSensitivity(), plan, 0.5, 100, rng);
  std::vector<const PoseObservation*> train;
  for (const auto& p : obs) {
    if (p.train) train.push_back(&p);
  }
  EXPECT_FALSE(fit_internal::GSensitivityDetermined(train));
  const StaticFitResult fit =
      FitStaticSensor(StaticFitOptions{}, Sensor::kGyro, obs, std::nullopt, std::nullopt);
  EXPECT_EQ(fit.fit.g_sensitivity.use, GSensitivityUse::kNotDetermined);
  EXPECT_TRUE(fit.fit.g_sensitivity.k_g.isZero(0.0));
  EXPECT_EQ(fit.dof, static_cast<int>(3 * train.size()) - 12);
  std::vector<PoseObservation> accel = obs;
  for (auto& p : accel) p.force_si.setZero();
  EXPECT_EQ(fit_internal::ChooseGSensitivity(StaticFitOptions::GSensitivity::kAuto, accel),
            GSensitivityUse::kNone);
}

}  // namespace
}  // namespace chambercal
