#include "core/sensor_model.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <random>

namespace chambercal {
namespace {

SensorParams RandomParams(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1, 1);
  SensorParams p;
  for (int i = 0; i < 3; ++i) p.k[i] = 26.0 * (1 + 0.05 * u(rng));
  for (int i = 0; i < 3; ++i) p.b[i] = 10 * u(rng);
  for (int i = 0; i < 6; ++i) p.alpha[i] = 0.02 * u(rng);
  return p;
}

TEST(SensorModel, VectorRoundTripKeepsEq5Order) {
  std::mt19937 rng(1);
  const SensorParams p = RandomParams(rng);
  const ParamVector theta = p.ToVector();
  EXPECT_EQ(theta[kKy], p.k[1]);
  EXPECT_EQ(theta[kBz], p.b[2]);
  EXPECT_EQ(theta[kAlphaZY], p.alpha[5]);
  EXPECT_EQ(SensorParams::FromVector(theta).ToVector(), theta);
  EXPECT_EQ(ParamIndex("alpha_yz"), kAlphaYZ);
  EXPECT_EQ(ParamIndex("nope"), -1);
}

TEST(SensorModel, TMatchesEq1) {
  SensorParams p;
  p.alpha << 1, 2, 3, 4, 5, 6;  // xy xz yx yz zx zy
  Eigen::Matrix3d expected;
  expected << 1, -4, 6,  //
      2, 1, -5,          //
      -1, 3, 1;
  EXPECT_EQ(p.T(), expected);
}

TEST(SensorModel, CorrectInvertsPredict) {
  std::mt19937 rng(2);
  const SensorParams p = RandomParams(rng);
  const Eigen::Vector3d s(0.3, -9.1, 2.2);
  EXPECT_LT((p.Correct(p.Predict(s)) - s).norm(), 1e-12);
}

// The analytic Jacobian d(s_meas)/d(theta) against central differences; the
// step is 1e-6 relative, so the truncation error O(h^2 * s''') is ~1e-10 of
// the output and the tolerance 1e-7 (relative) leaves room for round-off.
TEST(SensorModel, JacobianMatchesFiniteDifferences) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 20; ++trial) {
    const SensorParams p = RandomParams(rng);
    const Eigen::Vector3d s = Eigen::Vector3d::Random() * 9.81;
    ParamJacobian J;
    Eigen::Matrix3d J_true;
    p.Predict(s, &J, &J_true);
    const ParamVector theta = p.ToVector();
    for (int i = 0; i < kNumParams; ++i) {
      const double h = 1e-6 * std::max(1.0, std::abs(theta[i]));
      ParamVector tp = theta, tm = theta;
      tp[i] += h;
      tm[i] -= h;
      const Eigen::Vector3d d = (SensorParams::FromVector(tp).Predict(s) -
                                 SensorParams::FromVector(tm).Predict(s)) / (2 * h);
      EXPECT_LT((d - J.col(i)).norm(), 1e-7 * std::max(1.0, d.norm()))
          << "parameter " << ParamNames()[i];
    }
    for (int i = 0; i < 3; ++i) {
      Eigen::Vector3d sp = s, sm = s;
      sp[i] += 1e-6;
      sm[i] -= 1e-6;
      const Eigen::Vector3d d = (p.Predict(sp) - p.Predict(sm)) / 2e-6;
      EXPECT_LT((d - J_true.col(i)).norm(), 1e-6);
    }
  }
}

TEST(SensorModel, FromAffineRecoversParameters) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 20; ++trial) {
    const SensorParams p = RandomParams(rng);
    SensorParams q;
    ASSERT_TRUE(SensorParams::FromAffine(p.M(), p.b, &q));
    EXPECT_LT((q.ToVector() - p.ToVector()).norm(), 1e-10);
  }
  SensorParams q;
  EXPECT_FALSE(SensorParams::FromAffine(Eigen::Matrix3d::Zero(), Eigen::Vector3d::Zero(), &q));
}

}  // namespace
}  // namespace chambercal
