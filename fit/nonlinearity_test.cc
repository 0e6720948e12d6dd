#include "fit/nonlinearity.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "core/pose_plan.h"
#include "fit/testing/synthetic.h"
#include "tests/stat_util.h"

namespace chambercal {
namespace {

// A quadratic accelerometer on a rate table: y = u + c .* u.^2 + b + noise,
// u = M (g up + [w]x^2 r) [counts], every pose training (the plan is then
// symmetric but for its last +z pose); the lever arm is estimated, so the
// check works on the fit's 15 parameters.
struct QuadraticSweep {
  std::vector<PoseObservation> poses;
  StaticFitOptions options;
  StaticFitResult fit;
  NonlinearityFit check;
};

QuadraticSweep FitQuadratic(const Eigen::Vector3d& c, double sigma, int n, std::mt19937_64& rng) {
  const SensorParams truth = testing::ExampleAccel();
  const Eigen::Vector3d r(0.03, 0.02, 0.01);
  QuadraticSweep q;
  q.poses = testing::ObservePoses(truth, DefaultPosePlan(200), sigma, n, rng, r);
  for (PoseObservation& p : q.poses) {
    const Eigen::Vector3d u = truth.M() * (p.s_true_si + p.lever * r);
    p.mean += c.cwiseProduct(u.cwiseAbs2());
    p.train = true;
  }
  // The exact noise for noisy poses; noise-free ones keep the default floor
  // (a zero covariance cannot whiten).
  if (sigma > 0) q.options.variance_floor = 0;
  q.fit = FitStaticSensor(q.options, Sensor::kAccel, q.poses, truth, std::nullopt);
  EXPECT_EQ(q.fit.fit.lever_arm.use, LeverArmUse::kEstimated);
  const std::optional<NonlinearityFit> nl =
      CheckNonlinearity(NonlinearityOptions{}, q.options, q.fit.poses, q.fit.fit);
  EXPECT_TRUE(nl.has_value());
  if (nl) q.check = *nl;
  return q;
}

// The quadratic terms of the tests below: about 1 and -0.66 counts at 1 g
// (256 counts), 0.1 % and -0.07 % of the +-1 g range, none on z.
const Eigen::Vector3d kQuadratic(1.5e-5, -1e-5, 0);

// The one-step estimate evaluates u at the linear fit's M, which takes up
// part of the quadratic as scale: |dk / k| <= 2 |c| u_max (the quadratic's
// slope relative to the linear one at the top of the range, u_max ~ 270
// counts with the centripetal term: 0.8 %), and c's column (u^2) is then off
// by 2 dk / k: a relative error of at most 1.6 %, allowed as 2 % of |c|.
constexpr double kOneStepRelative = 0.02;

TEST(Nonlinearity, NoiseFreeQuadraticRecovered) {
  std::mt19937_64 rng(1);
  const QuadraticSweep q = FitQuadratic(kQuadratic, 0.0, 100, rng);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(q.check.axis[i].quadratic, kQuadratic[i],
                kOneStepRelative * kQuadratic.cwiseAbs().maxCoeff())
        << i;
    EXPECT_GT(q.check.axis[i].range, 2 * 250.0) << i;  // the +-1 g poses' u, counts
    EXPECT_NEAR(q.check.axis[i].pct, 100 * q.check.axis[i].quadratic * q.check.axis[i].range / 8,
                1e-12);
  }
}

// With noise (0.8 counts a sample, 200 samples a pose: 0.057 counts a pose
// mean), each c_a is within 5.3 sigma of the truth plus the one-step
// allowance (3 axes x P(|N(0,1)| > 5.3) = 3.5e-7). x and y are significant:
// their |c| / sigma exceeds 11 (checked: a property of the pose set, not of
// the draw), so |z| < 5.1 (p = 1e-6 / 3) needs an error of 11 x 0.98 - 5.1
// > 5.3 sigma (probability 2 x 6e-8); z, with c = 0, is significant with
// probability 3.3e-7.
TEST(Nonlinearity, QuadraticAccelerometerIsRecoveredAndSignificant) {
  std::mt19937_64 rng(testing::TestSeed(21));
  const QuadraticSweep q = FitQuadratic(kQuadratic, 0.8, 200, rng);
  ASSERT_TRUE(q.fit.fit.converged);
  for (int i = 0; i < 3; ++i) {
    const AxisNonlinearity& a = q.check.axis[i];
    EXPECT_LT(std::abs(a.quadratic - kQuadratic[i]),
              5.3 * a.quadratic_std + kOneStepRelative * std::abs(kQuadratic[i]))
        << i;
    EXPECT_NEAR(a.quadratic_std, std::sqrt(q.check.covariance(i, i)), 1e-15);
  }
  for (int i : {0, 1}) {
    ASSERT_GT(std::abs(kQuadratic[i]) / q.check.axis[i].quadratic_std, 11) << i;
    EXPECT_TRUE(q.check.axis[i].significant) << i << " z " << q.check.axis[i].z;
  }
  EXPECT_FALSE(q.check.axis[2].significant) << q.check.axis[2].z;
  EXPECT_TRUE(q.check.AnySignificant());
}

// A linear accelerometer (default plan, even poses train): per trial z_a =
// c_a / sigma_a ~ N(0, 1) (c is linear in the noise to first order), so over
// 400 trials sum z_a^2 ~ chi2_400 per axis: the reported sigma matches the
// Monte-Carlo spread (false failure 3 axes x 2 tails x 2e-6). A trial is
// significant with probability 1e-6, so two or more of 400 have probability
// 8e-8.
TEST(Nonlinearity, LinearSensorSigmaMatchesMonteCarloSpreadAndIsNotSignificant) {
  std::mt19937_64 rng(testing::TestSeed(22));
  const SensorParams truth = testing::ExampleAccel();
  const PosePlan plan = DefaultPosePlan(100);
  StaticFitOptions o;
  o.variance_floor = 0;
  const int trials = 400;
  Eigen::Vector3d sum_z2 = Eigen::Vector3d::Zero();
  int significant = 0;
  for (int t = 0; t < trials; ++t) {
    const auto obs = testing::ObservePoses(truth, plan, 0.8, 200, rng);
    const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, truth, std::nullopt);
    ASSERT_TRUE(r.fit.converged);
    const std::optional<NonlinearityFit> nl =
        CheckNonlinearity(NonlinearityOptions{}, o, r.poses, r.fit);
    ASSERT_TRUE(nl.has_value());
    for (int i = 0; i < 3; ++i) sum_z2[i] += nl->axis[i].z * nl->axis[i].z;
    significant += nl->AnySignificant() ? 1 : 0;
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(sum_z2[i], testing::ChiSquareLowerQuantile(2e-6, trials)) << i;
    EXPECT_LT(sum_z2[i], testing::ChiSquareUpperQuantile(2e-6, trials)) << i;
  }
  EXPECT_LE(significant, 1);
}

// Four poses determine the 12 parameters and nothing more (12 residuals):
// the quadratic terms are then not determined, and the check gives no result
// rather than a number; the six faces (18 residuals, 15 unknowns) determine
// them.
TEST(Nonlinearity, UndeterminedWithoutSpareResiduals) {
  std::mt19937_64 rng(1);
  auto fit_faces = [&rng](const std::vector<int>& ids) {
    PosePlan plan;
    for (const Pose& p : DefaultPosePlan(0).poses) {
      if (std::find(ids.begin(), ids.end(), p.id) != ids.end()) plan.poses.push_back(p);
    }
    auto obs = testing::ObservePoses(testing::ExampleAccel(), plan, 0.5, 100, rng);
    for (PoseObservation& p : obs) p.train = true;
    const StaticFitOptions o;
    const StaticFitResult r = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt);
    EXPECT_TRUE(r.fit.converged);
    return CheckNonlinearity(NonlinearityOptions{}, o, r.poses, r.fit);
  };
  EXPECT_FALSE(fit_faces({0, 2, 4, 5}).has_value());
  EXPECT_TRUE(fit_faces({0, 1, 2, 3, 4, 5}).has_value());
}

}  // namespace
}  // namespace chambercal
