#include "thermal/thermal_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "thermal/compensator.h"

namespace chambercal {
namespace {

TEST(ThermalFit, PolynomialRecoversExactCubic) {
  std::vector<double> dt = {-65, -40, -15, 10, 35, 60}, y, sd(6, 0.01);
  for (double d : dt) y.push_back(1 + 0.1 * d - 0.002 * d * d + 3e-5 * d * d * d);
  const ParamPolynomial p = FitPolynomial(dt, y, sd, 3, false);
  EXPECT_NEAR(p.coeffs[0], 1, 1e-9);
  EXPECT_NEAR(p.coeffs[1], 0.1, 1e-10);
  EXPECT_NEAR(p.coeffs[2], -0.002, 1e-12);
  EXPECT_NEAR(p.coeffs[3], 3e-5, 1e-14);
  EXPECT_NEAR(p.chi2, 0, 1e-12);
  EXPECT_EQ(p.dof, 2);
}

// The weighted fit's coefficient covariance must match the Monte-Carlo spread
// (2000 draws: relative standard error of the std is 1.6 %, tolerance 8 %).
TEST(ThermalFit, CovarianceMatchesSpread) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal;
  std::vector<double> dt = {-65, -40, -15, 10, 35, 60}, sd = {0.1, 0.2, 0.1, 0.3, 0.1, 0.2};
  double sum_sq = 0, var = 0;
  for (int t = 0; t < 2000; ++t) {
    std::vector<double> y;
    for (size_t i = 0; i < dt.size(); ++i) y.push_back(2 + 0.01 * dt[i] + sd[i] * normal(rng));
    const ParamPolynomial p = FitPolynomial(dt, y, sd, 1, false);
    sum_sq += std::pow(p.coeffs[1] - 0.01, 2);
    var += p.covariance(1, 1);
  }
  EXPECT_NEAR(std::sqrt(sum_sq / var), 1.0, 0.08);
}

TEST(ThermalFit, OrderSelectionFollowsTheData) {
  FitArtifact fit;
  std::mt19937_64 rng(9);
  std::normal_distribution<double> normal;
  for (int i = 0; i < 6; ++i) {
    PlateauFit p;
    p.plateau = i;
    p.temp_c = -40 + 25 * i;
    const double d = p.temp_c - 25;
    for (int s = 0; s < 2; ++s) {
      p.sensor[s].converged = true;
      p.sensor[s].covariance = ParamMatrix::Identity() * 1e-4;
      // k_x: strong cubic; b_x: constant; others: linear.
      for (int j = 0; j < kNumParams; ++j) p.sensor[s].params[j] = 1 + 0.001 * d + 0.01 * normal(rng);
      p.sensor[s].params[kKx] = 26 + 0.05 * d + 1e-3 * d * d + 1e-5 * d * d * d + 0.01 * normal(rng);
      p.sensor[s].params[kBx] = 5 + 0.01 * normal(rng);
    }
    fit.plateaus.push_back(p);
  }
  ThermalSummary summary;
  const ThermalModel m = FitThermalModel(ThermalOptions{}, fit, &summary);
  EXPECT_EQ(summary.order[0][kKx], 3);
  EXPECT_EQ(summary.order[0][kBx], 0);
  EXPECT_EQ(summary.order[0][kKy], 1);
  EXPECT_DOUBLE_EQ(m.t_min_c, -40);
  EXPECT_DOUBLE_EQ(m.t_max_c, 85);
  EXPECT_GT(m.params[0][kKx].loo_rms, 0);
}

TEST(ThermalFit, SkipsUnconvergedPlateaus) {
  FitArtifact fit;
  for (int i = 0; i < 4; ++i) {
    PlateauFit p;
    p.plateau = i;
    p.temp_c = 10.0 * i;
    for (int s = 0; s < 2; ++s) {
      p.sensor[s].converged = i != 2;
      p.sensor[s].covariance = ParamMatrix::Identity();
      p.sensor[s].params = ParamVector::Ones();
    }
    fit.plateaus.push_back(p);
  }
  ThermalSummary summary;
  FitThermalModel(ThermalOptions{}, fit, &summary);
  EXPECT_EQ(summary.plateaus_used, 3);
  ASSERT_EQ(summary.plateaus_skipped.size(), 1u);
  EXPECT_EQ(summary.plateaus_skipped[0], 2);
}

TEST(Compensator, ClampsOutsideTheRange) {
  ThermalModel m;
  m.t_min_c = 0;
  m.t_max_c = 50;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      m.params[s][i].order = 1;
      m.params[s][i].coeffs = {i < 3 ? 10.0 : 0.0, i == kBx ? 0.1 : 0.0};
      m.params[s][i].covariance = Eigen::Matrix2d::Zero();
    }
  }
  Compensator c(m);
  bool clamped = false;
  const Eigen::Vector3d in(10, 20, 30);
  const Eigen::Vector3d inside = c.Apply(Sensor::kAccel, in, 25, &clamped);
  EXPECT_FALSE(clamped);
  EXPECT_NEAR(inside[0], (10 - 0.0) / 10, 1e-12);
  const Eigen::Vector3d outside = c.Apply(Sensor::kAccel, in, 80, &clamped);
  EXPECT_TRUE(clamped);
  EXPECT_NEAR(outside[0], (10 - 0.1 * 25) / 10, 1e-12);  // evaluated at 50 degC
}

}  // namespace
}  // namespace chambercal
