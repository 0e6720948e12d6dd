#include "fit/consistency.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "core/pose_plan.h"
#include "fit/testing/synthetic.h"

namespace chambercal {
namespace {


// Reference values from closed forms that do not use the incomplete gamma
// function: Q(1/2, x/2) = erfc(sqrt(x/2)) (1 dof), Q(3/2, x/2) =
// erfc(sqrt(x/2)) + sqrt(2x/pi) e^(-x/2) (3 dof), and for even dof = 2m
// Q(m, x/2) = e^(-x/2) sum_{j<m} (x/2)^j / j! (Abramowitz & Stegun 26.4.21).
double EvenDofTail(double x, int dof) {
  double term = 1, sum = 1;
  for (int j = 1; j < dof / 2; ++j) {
    term *= 0.5 * x / j;
    sum += term;
  }
  return std::exp(-0.5 * x) * sum;
}

TEST(Consistency, ChiSquareTailMatchesClosedForms) {
  // Textbook critical values (5 %): 3.841459 (1 dof), 18.307038 (10 dof).
  EXPECT_NEAR(ChiSquareUpperTail(3.841458820694124, 1), 0.05, 1e-12);
  EXPECT_NEAR(ChiSquareUpperTail(18.307038053275146, 10), 0.05, 1e-12);
  for (double x : {0.01, 0.5, 2.0, 7.0, 30.0, 200.0, 1400.0}) {
    const double q1 = std::erfc(std::sqrt(0.5 * x));
    const double q3 = q1 + std::sqrt(2 * x / 3.14159265358979323846) * std::exp(-0.5 * x);
    EXPECT_NEAR(ChiSquareUpperTail(x, 1) / q1, 1.0, 1e-10) << x;
    if (q3 > 0) {
      EXPECT_NEAR(ChiSquareUpperTail(x, 3) / q3, 1.0, 1e-10) << x;
    }
    for (int dof : {2, 30, 70, 200}) {
      const double q = EvenDofTail(x, dof);
      if (q > 1e-300) {
        EXPECT_NEAR(ChiSquareUpperTail(x, dof) / q, 1.0, 1e-10) << x << " " << dof;
      }
    }
  }
  EXPECT_EQ(ChiSquareUpperTail(0, 5), 1.0);
  // Far tail without underflow to 1 - P: e^-500 = 7.12e-218.
  EXPECT_NEAR(ChiSquareUpperTail(1000, 2) / std::exp(-500.0), 1.0, 1e-10);
}

SensorFit FitAndCheck(const std::vector<PoseObservation>& obs) {
  StaticFitOptions o;
  o.variance_floor = 0;
  SensorFit fit = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt).fit;
  ConsistencyOptions c;
  c.worst_poses = 27;
  CheckConsistency(c, o, obs, &fit);
  return fit;
}

// The block leave-one-out identity against brute force: refit without each
// training pose and whiten its prediction error by its covariance
// (C_i + J Cov_(i) J^T). Both sides are deterministic functions of the same
// data, equal up to the solver's tolerance.
TEST(Consistency, StudentizedResidualEqualsBruteForceLeaveOneOut) {
  std::mt19937_64 rng(3);
  const std::vector<PoseObservation> obs = testing::ObservePoses(testing::ExampleAccel(), DefaultPosePlan(100), 0.8, 400, rng);
  StaticFitOptions o;
  o.variance_floor = 0;
  const SensorFit fit = FitStaticSensor(o, Sensor::kAccel, obs, std::nullopt, std::nullopt).fit;
  const std::vector<PoseDiscrepancy> d = PoseDiscrepancies(o, obs, fit.params);
  ASSERT_EQ(d.size(), obs.size());
  for (size_t i = 0; i < obs.size(); ++i) {
    ASSERT_EQ(d[i].pose, obs[i].pose);
    if (!obs[i].train) {
      // A test pose's rho already is its whitened prediction error (RMS).
      EXPECT_NEAR(d[i].t2, 3 * fit.residuals[i].rho * fit.residuals[i].rho, 1e-6 * (1 + d[i].t2));
      continue;
    }
    std::vector<PoseObservation> without = obs;
    without[i].train = false;
    const SensorFit loo =
        FitStaticSensor(o, Sensor::kAccel, without, std::nullopt, std::nullopt).fit;
    EXPECT_NEAR(d[i].t2, 3 * loo.residuals[i].rho * loo.residuals[i].rho, 1e-4 * (1 + d[i].t2))
        << "pose " << obs[i].pose;
  }
}

// With a correct model, 100 fits of chi2 ~ chi-square(30): the gate must
// not trip (probability of a trip in 100 fits <= 100 x 1e-6 = 1e-4), and
// the mean chi2 is 30 with standard error sqrt(60 / 100) = 0.77, so |mean -
// 30| < 4 fails with probability < 2e-7.
TEST(Consistency, CleanFitsPassTheGate) {
  std::mt19937_64 rng(11);
  double sum = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const SensorFit fit = FitAndCheck(testing::ObservePoses(testing::ExampleAccel(), DefaultPosePlan(100), 0.8, 400, rng));
    ASSERT_EQ(fit.dof, 30);
    EXPECT_EQ(fit.status, "converged") << ConsistencyText(fit);
    EXPECT_GE(fit.p_value, 0);
    sum += fit.chi2;
  }
  EXPECT_NEAR(sum / 100, 30.0, 4.0);
}

// One training pose's up vector mislabelled by a small tilt of 0.01 rad
// (0.01 g = 2.6 counts at 26 counts/(m/s^2), against a mean noise of 0.8 /
// sqrt(400) = 0.04 counts): chi2 ~ 30 + (2.6 / 0.04)^2 (1 - h) ~ 3000, p ~ 0.
// Its leave-one-out t2 does not contain its own pull on the fit: without
// noise it is ~3300, the next pose's (pulled by it) ~680; t2 = |a + n|^2
// with n ~ N(0, I3) moves each by about 2 |a| (115 and 52), so the order
// cannot swap by chance.
TEST(Consistency, MislabelledPoseTripsTheGateAndIsNamed) {
  std::mt19937_64 rng(5);
  std::vector<PoseObservation> obs = testing::ObservePoses(testing::ExampleAccel(), DefaultPosePlan(100), 0.8, 400, rng);
  PoseObservation& bad = obs[12];  // corner (+1, +1, +1), a training pose
  ASSERT_TRUE(bad.train);
  const Eigen::Vector3d axis = Eigen::Vector3d(1, -1, 0).normalized();
  bad.s_true_si = Eigen::AngleAxisd(0.01, axis) * bad.s_true_si;
  const SensorFit fit = FitAndCheck(obs);
  EXPECT_EQ(fit.status, kStatusInconsistent);
  EXPECT_LT(fit.p_value, 1e-6);
  ASSERT_FALSE(fit.worst_poses.empty());
  EXPECT_EQ(fit.worst_poses[0].pose, 12) << ConsistencyText(fit);
  EXPECT_GT(fit.worst_poses[0].t2, 1.5 * fit.worst_poses[1].t2) << ConsistencyText(fit);
}

}  // namespace
}  // namespace chambercal
