#include "fit/rotation.h"

#include <gtest/gtest.h>

#include <Eigen/LU>

#include <cmath>
#include <random>

namespace chambercal {
namespace {

SensorParams SomeGyro() {
  SensorParams p;
  p.k = Eigen::Vector3d(823.0, 818.5, 830.2);
  p.b = Eigen::Vector3d(-12.0, 30.5, 4.0);
  p.alpha << 0.004, -0.006, 0.003, 0.008, -0.002, 0.005;
  return p;
}

TEST(Rotation, ExpLogRoundTripAndOrthogonality) {
  const Eigen::Vector3d phi(0.3, -1.2, 2.0);
  const Eigen::Matrix3d r = ExpSO3(phi);
  EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 1e-14);
  EXPECT_NEAR(r.determinant(), 1.0, 1e-14);
  EXPECT_LT((LogSO3(r) - phi).norm(), 1e-12);
  // Tiny angles use the series.
  const Eigen::Vector3d small(1e-6, -2e-6, 3e-7);
  EXPECT_LT((ExpSO3(small) - (Eigen::Matrix3d::Identity() + Skew(small))).norm(), 1e-11);
}

// Exp(phi + d) = Exp(phi) Exp(J_r d) to second order: with |d| = 1e-6 the
// remainder is ~1e-12.
TEST(Rotation, RightJacobianIsFirstOrderExact) {
  for (const Eigen::Vector3d& phi :
       {Eigen::Vector3d(0.3, -1.2, 2.0), Eigen::Vector3d(1e-5, 0, 2e-5)}) {
    for (int i = 0; i < 3; ++i) {
      const Eigen::Vector3d d = 1e-6 * Eigen::Vector3d::Unit(i);
      const Eigen::Matrix3d lhs = ExpSO3(phi + d);
      const Eigen::Matrix3d rhs = ExpSO3(phi) * ExpSO3(RightJacobianSO3(phi) * d);
      EXPECT_LT((lhs - rhs).norm(), 1e-11);
    }
  }
}

TEST(Rotation, CorrectWithJacobianMatchesModelAndFiniteDifferences) {
  const SensorParams p = SomeGyro();
  const Eigen::Vector3d y(500, -300, 1200);
  ParamJacobian j;
  Eigen::Matrix3d j_y;
  const Eigen::Vector3d c = CorrectWithJacobian(p, y, &j, &j_y);
  EXPECT_LT((c - p.Correct(y)).norm(), 1e-14);
  const ParamVector theta = p.ToVector();
  for (int i = 0; i < kNumParams; ++i) {
    const double h = 1e-6 * std::max(1.0, std::abs(theta[i]));
    ParamVector tp = theta, tm = theta;
    tp[i] += h;
    tm[i] -= h;
    const Eigen::Vector3d fd =
        (SensorParams::FromVector(tp).Correct(y) - SensorParams::FromVector(tm).Correct(y)) /
        (2 * h);
    EXPECT_LT((fd - j.col(i)).norm(), 1e-8 * std::max(1.0, fd.norm())) << ParamNames()[i];
  }
  EXPECT_LT((j_y * Eigen::Vector3d(1, 2, 3) - (p.Correct(y + Eigen::Vector3d(1, 2, 3)) - c)).norm(),
            1e-12);
}

// A turn at constant calibrated rate about a fixed axis integrates to
// Exp(omega * T) exactly (the steps commute).
TEST(Rotation, IntegratesConstantRateExactly) {
  const SensorParams p = SomeGyro();
  const Eigen::Vector3d omega(0.4, -0.9, 1.3);  // rad/s
  const Eigen::Vector3d y = p.Predict(omega);
  std::vector<double> t;
  std::vector<Eigen::Vector3d> ys;
  for (int i = 0; i <= 150; ++i) {
    t.push_back(0.01 * i);
    ys.push_back(y);
  }
  const IntegratedRotation ir = IntegrateRotation(p, MakeRateIntervals(t, ys), false);
  EXPECT_LT((ir.R - ExpSO3(omega * 1.5)).norm(), 1e-12);
}

// The forward-mode Jacobian of the integrated rotation against central
// differences of Log(R(theta)^T R(theta + h e_i)) / h, on a random-rate
// motion. Truncation error of the central difference ~ h^2 |R'''| with
// h = 1e-6 relative: far below the 1e-7 tolerance.
TEST(Rotation, IntegrationJacobianMatchesFiniteDifferences) {
  const SensorParams p = SomeGyro();
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0, 1);
  std::vector<double> t;
  std::vector<Eigen::Vector3d> ys;
  for (int i = 0; i <= 200; ++i) {
    t.push_back(0.01 * i + 1e-4 * (i % 3));  // uneven steps
    const Eigen::Vector3d omega(std::sin(0.03 * i) * 2 + 0.1 * n(rng), std::cos(0.05 * i),
                                0.5 * n(rng));
    ys.push_back(p.Predict(omega));
  }
  const RateIntervals iv = MakeRateIntervals(t, ys);
  const IntegratedRotation ir = IntegrateRotation(p, iv, true);
  const ParamVector theta = p.ToVector();
  for (int i = 0; i < kNumParams; ++i) {
    const double h = 1e-6 * std::max(1.0, std::abs(theta[i]));
    ParamVector tp = theta, tm = theta;
    tp[i] += h;
    tm[i] -= h;
    const Eigen::Matrix3d rp = IntegrateRotation(SensorParams::FromVector(tp), iv, false).R;
    const Eigen::Matrix3d rm = IntegrateRotation(SensorParams::FromVector(tm), iv, false).R;
    const Eigen::Vector3d fd = LogSO3(rm.transpose() * rp) / (2 * h);
    EXPECT_LT((fd - ir.J_phi_theta.col(i)).norm(), 1e-7 * std::max(1.0, fd.norm()))
        << ParamNames()[i] << ": fd " << fd.transpose() << " analytic "
        << ir.J_phi_theta.col(i).transpose();
  }
}

// The propagated noise covariance against Monte-Carlo integration of noisy
// samples: 2000 draws give the variance to sqrt(2/2000) = 3 %; 12 % is 4 sigma.
TEST(Rotation, NoiseCovarianceMatchesMonteCarlo) {
  const SensorParams p = SomeGyro();
  const double sigma = 4.0;  // counts per sample
  std::vector<double> t;
  std::vector<Eigen::Vector3d> clean;
  for (int i = 0; i <= 150; ++i) {
    t.push_back(0.01 * i);
    clean.push_back(p.Predict(Eigen::Vector3d(0, 1.5 * std::sin(3.14159 * i / 150), 0.2)));
  }
  const Eigen::Matrix3d c = sigma * sigma * Eigen::Matrix3d::Identity();
  const IntegratedRotation ref = IntegrateRotation(p, MakeRateIntervals(t, clean), false, &c);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0, sigma);
  Eigen::Matrix3d emp = Eigen::Matrix3d::Zero();
  const int trials = 2000;
  for (int k = 0; k < trials; ++k) {
    std::vector<Eigen::Vector3d> y = clean;
    for (auto& v : y) v += Eigen::Vector3d(n(rng), n(rng), n(rng));
    const Eigen::Matrix3d r = IntegrateRotation(p, MakeRateIntervals(t, y), false).R;
    const Eigen::Vector3d d = LogSO3(ref.R.transpose() * r);
    emp += d * d.transpose() / trials;
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(emp(i, i) / ref.noise_cov(i, i), 1.0, 0.12) << i;
  }
}

}  // namespace
}  // namespace chambercal
