#include "thermal/thermal_fit.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <functional>
#include <random>

#include "core/error.h"
#include "tests/stat_util.h"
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

// The weighted fit's coefficient covariance must match the Monte-Carlo spread.
// The fit is linear with the exact noise sd, so each draw's (c - truth)^T C^-1
// (c - truth) ~ chi2_2 exactly, and over 2000 draws the sum ~ chi2_4000;
// each coefficient's sum of (error / sd)^2 ~ chi2_2000. False failure: 6
// tails x 1.6e-5 = 9.6e-5. Power: a covariance 10 % too small or large fails
// the pooled check half the time.
TEST(ThermalFit, CovarianceMatchesSpread) {
  std::mt19937_64 rng(testing::TestSeed(5));
  std::normal_distribution<double> normal;
  std::vector<double> dt = {-65, -40, -15, 10, 35, 60}, sd = {0.1, 0.2, 0.1, 0.3, 0.1, 0.2};
  const int draws = 2000;
  Eigen::Vector2d sum_z2 = Eigen::Vector2d::Zero();
  double sum_m2 = 0;
  for (int t = 0; t < draws; ++t) {
    std::vector<double> y;
    for (size_t i = 0; i < dt.size(); ++i) y.push_back(2 + 0.01 * dt[i] + sd[i] * normal(rng));
    const ParamPolynomial p = FitPolynomial(dt, y, sd, 1, false);
    const Eigen::Vector2d e(p.coeffs[0] - 2, p.coeffs[1] - 0.01);
    const Eigen::Matrix2d c = p.covariance;
    sum_z2 += e.cwiseAbs2().cwiseQuotient(c.diagonal());
    sum_m2 += e.dot(c.ldlt().solve(e));
  }
  const double tail = 1.6e-5;
  EXPECT_GT(sum_m2, testing::ChiSquareLowerQuantile(tail, 2 * draws)) << sum_m2 / (2 * draws);
  EXPECT_LT(sum_m2, testing::ChiSquareUpperQuantile(tail, 2 * draws)) << sum_m2 / (2 * draws);
  for (int i = 0; i < 2; ++i) {
    EXPECT_GT(sum_z2[i], testing::ChiSquareLowerQuantile(tail, draws)) << i;
    EXPECT_LT(sum_z2[i], testing::ChiSquareUpperQuantile(tail, draws)) << i;
  }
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
      for (int j = 0; j < kNumParams; ++j)
        p.sensor[s].params[j] = 1 + 0.001 * d + 0.01 * normal(rng);
      p.sensor[s].params[kKx] =
          26 + 0.05 * d + 1e-3 * d * d + 1e-5 * d * d * d + 0.01 * normal(rng);
      p.sensor[s].params[kBx] = 5 + 0.01 * normal(rng);
    }
    fit.plateaus.push_back(p);
  }
  // One draw, so the criterion that rarely overfits: AICc.
  ThermalOptions options;
  options.criterion = ThermalOptions::Criterion::kAicc;
  ThermalSummary summary;
  const ThermalModel m = FitThermalModel(options, fit, &summary);
  EXPECT_EQ(m.criterion, "aicc");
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

// Plateau fits at `temps_c` whose parameters all scatter about 1 (no
// temperature dependence) with standard deviation 0.01 (covariance 1e-4).
FitArtifact FlatFit(const std::vector<double>& temps_c, uint64_t seed) {
  FitArtifact fit;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  for (size_t i = 0; i < temps_c.size(); ++i) {
    PlateauFit p;
    p.plateau = static_cast<int>(i);
    p.temp_c = temps_c[i];
    for (int s = 0; s < 2; ++s) {
      p.sensor[s].converged = true;
      p.sensor[s].covariance = ParamMatrix::Identity() * 1e-4;
      for (int j = 0; j < kNumParams; ++j) p.sensor[s].params[j] = 1 + 0.01 * normal(rng);
    }
    fit.plateaus.push_back(p);
  }
  return fit;
}

// A single plateau, or plateaus whose temperatures span less than
// min_span_c, cannot determine a slope: an input error naming the span,
// never a polynomial through the noise.
TEST(ThermalFit, RefusesASinglePlateauOrANarrowSpan) {
  for (const std::vector<double>& temps :
       {std::vector<double>{25}, std::vector<double>{24, 25, 26, 27, 28.9}}) {
    try {
      FitThermalModel(ThermalOptions{}, FlatFit(temps, 3), nullptr);
      ADD_FAILURE() << temps.size() << " plateaus: no error";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kInput);
      EXPECT_NE(e.message().find("usable plateau"), std::string::npos) << e.message();
      EXPECT_NE(e.hint().find("--constant"), std::string::npos) << e.hint();
    }
  }
  // The limit is an option: 4.9 degC passes with min_span_c = 4.
  ThermalOptions narrow;
  narrow.min_span_c = 4;
  const ThermalModel m = FitThermalModel(narrow, FlatFit({24, 25, 26, 27, 28.9}, 3), nullptr);
  EXPECT_EQ(m.method, ModelMethod::kTwoStage);
  // Two plateaus 5 degC apart meet the default.
  EXPECT_EQ(FitThermalModel(ThermalOptions{}, FlatFit({20, 25}, 3), nullptr).method,
            ModelMethod::kTwoStage);
}

// With allow_constant the same sweeps give an order-0 model labelled
// "constant": the weighted mean of the plateaus (equal weights here), its
// variance 1e-4 / n, and a warning saying why.
TEST(ThermalFit, ConstantModelIsLabelledAndIsThePlateauMean) {
  for (const std::vector<double>& temps :
       {std::vector<double>{25}, std::vector<double>{24, 25, 26, 27, 28.9}}) {
    const FitArtifact fit = FlatFit(temps, 4);
    ThermalOptions options;
    options.allow_constant = true;
    ThermalSummary summary;
    const ThermalModel m = FitThermalModel(options, fit, &summary);
    EXPECT_EQ(m.method, ModelMethod::kConstant);
    ASSERT_FALSE(summary.warnings.empty());
    EXPECT_NE(summary.warnings[0].find("constant model"), std::string::npos);
    EXPECT_DOUBLE_EQ(m.t_min_c, temps.front());
    EXPECT_DOUBLE_EQ(m.t_max_c, temps.back());
    const double n = static_cast<double>(temps.size());
    for (int s = 0; s < 2; ++s) {
      for (int j = 0; j < kNumParams; ++j) {
        const ParamPolynomial& p = m.params[s][j];
        EXPECT_EQ(p.order, 0) << s << " " << j;
        ASSERT_EQ(p.coeffs.size(), 1u);
        double mean = 0;
        for (const PlateauFit& pf : fit.plateaus) mean += pf.sensor[s].params[j] / n;
        EXPECT_NEAR(p.coeffs[0], mean, 1e-12);
        // chi2/dof inflation may only widen the variance of the mean.
        EXPECT_GE(p.covariance(0, 0), 1e-4 / n * (1 - 1e-12));
      }
    }
    // The model evaluates to the same value anywhere (no slope to
    // extrapolate).
    EXPECT_EQ(m.Evaluate(Sensor::kAccel, -40).k, m.Evaluate(Sensor::kAccel, 85).k);
  }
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

namespace chambercal {
namespace {

// n plateaus from -40 to 85 degC with every parameter given by `value(param,
// dT)` plus noise of standard deviation `sd` (diagonal covariance sd^2,
// optionally k_x / b_x correlated with coefficient rho).
FitArtifact SyntheticFit(int n, double sd, double rho, uint64_t seed,
                         const std::function<double(int, double)>& value,
                         const std::vector<PlateauDirection>& directions = {}) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  ParamMatrix cov = ParamMatrix::Identity() * sd * sd;
  cov(kKx, kBx) = cov(kBx, kKx) = rho * sd * sd;
  const ParamMatrix chol = cov.llt().matrixL();
  FitArtifact fit;
  for (int i = 0; i < n; ++i) {
    PlateauFit p;
    p.plateau = i;
    p.temp_c = directions.empty() ? -40 + 125.0 * i / (n - 1) : 0;
    p.direction = directions.empty()
                      ? (i == 0 ? PlateauDirection::kFirst : PlateauDirection::kHeating)
                      : directions[i];
    for (int s = 0; s < 2; ++s) {
      ParamVector z;
      for (int j = 0; j < kNumParams; ++j) z[j] = normal(rng);
      const ParamVector e = chol * z;
      p.sensor[s].converged = true;
      p.sensor[s].covariance = cov;
      for (int j = 0; j < kNumParams; ++j) p.sensor[s].params[j] = value(j, p.temp_c - 25) + e[j];
    }
    fit.plateaus.push_back(p);
  }
  return fit;
}

// AIC with known variances picks the true (linear) order most of the time.
// For nested linear fits with known variances the chi2 drops from order 1 to
// 2 and from 2 to 3 are independent chi2_1 variables X1, X2, so order 1 wins
// (chi2 + 2k smallest) iff X1 < 2 and X1 + X2 < 4: probability
//   q = int_0^sqrt(2) sqrt(2 / pi) exp(-u^2 / 2) erf(sqrt((4 - u^2) / 2)) du
// (x = u^2), about 0.73. Order 0 loses: the slope is ~9 sd of its estimate
// (P < 1e-15); order 3 for k_x's cubic term (hundreds of sd) always wins. The
// count of right choices over 300 draws is Binomial(300, q); the bound is
// its 1e-4 lower quantile.
double ProbabilityAicKeepsLinear() {
  const int n = 2000;  // Simpson's rule: the integrand is smooth
  const double h = std::sqrt(2.0) / n;
  double sum = 0;
  for (int i = 0; i <= n; ++i) {
    const double u = i * h;
    const double f = std::sqrt(2 / M_PI) * std::exp(-u * u / 2) * std::erf(std::sqrt((4 - u * u) / 2));
    sum += f * (i == 0 || i == n ? 1 : i % 2 ? 4 : 2);
  }
  return sum * h / 3;
}

TEST(ThermalFit, AicChoosesTheTrueOrderMostOfTheTime) {
  int right = 0, cubic_right = 0;
  const int draws = 300;
  const uint64_t seed = testing::TestSeed(1000);
  for (int t = 0; t < draws; ++t) {
    const FitArtifact fit = SyntheticFit(8, 0.01, 0, seed + t, [](int j, double d) {
      return j == kKx ? 26 + 0.05 * d + 1e-3 * d * d + 1e-5 * d * d * d : 1 + 0.001 * d;
    });
    ThermalSummary summary;
    FitThermalModel(ThermalOptions{}, fit, &summary);
    right += summary.order[0][kKy] == 1;
    cubic_right += summary.order[0][kKx] == 3;
  }
  const double q = ProbabilityAicKeepsLinear();
  int lo = 0, hi = draws;
  while (testing::BinomialLowerTail(draws, q, lo) < 5e-5) ++lo;
  while (testing::BinomialUpperTail(draws, q, hi) < 5e-5) --hi;
  EXPECT_GE(right, lo) << "q = " << q;
  EXPECT_LE(right, hi) << "q = " << q;
  EXPECT_EQ(cubic_right, draws);
}

TEST(ThermalFit, FixedOrderIsUsedForEveryParameter) {
  const FitArtifact fit = SyntheticFit(6, 0.01, 0, 3, [](int, double d) { return 1 + 1e-3 * d; });
  ThermalOptions options;
  options.fixed_order = 2;
  ThermalSummary summary;
  const ThermalModel m = FitThermalModel(options, fit, &summary);
  for (int s = 0; s < 2; ++s) {
    for (int j = 0; j < kNumParams; ++j) EXPECT_EQ(m.params[s][j].order, 2);
  }
}

// A parameter the fit held (zero variance at every plateau, a reference-free
// gauge) becomes a constant with zero covariance, not an infinite weight.
TEST(ThermalFit, HeldParameterBecomesAnExactConstant) {
  FitArtifact fit = SyntheticFit(5, 0.01, 0, 4, [](int, double d) { return 1 + 1e-3 * d; });
  for (PlateauFit& p : fit.plateaus) {
    p.sensor[0].params[kAlphaXY] = 0;
    p.sensor[0].covariance.row(kAlphaXY).setZero();
    p.sensor[0].covariance.col(kAlphaXY).setZero();
  }
  const ThermalModel m = FitThermalModel(ThermalOptions{}, fit, nullptr);
  EXPECT_EQ(m.params[0][kAlphaXY].order, 0);
  EXPECT_EQ(m.params[0][kAlphaXY].coeffs[0], 0.0);
  EXPECT_EQ(m.params[0][kAlphaXY].covariance(0, 0), 0.0);
  EXPECT_TRUE(m.coeff_covariance[0].allFinite());
  // Held at some plateaus only: inconsistent input.
  fit.plateaus[0].sensor[0].covariance(kAlphaXY, kAlphaXY) = 1e-4;
  EXPECT_THROW(FitThermalModel(ThermalOptions{}, fit, nullptr), Error);
}

// The joint coefficient covariance: its diagonal blocks are the per-parameter
// covariances, and the cross block of k_x and b_x (correlated -0.8 at every
// plateau) matches the Monte-Carlo covariance of the fitted coefficients.
// Known variances (no chi2 inflation) and a linear fit: (dk, db) is exactly
// Gaussian with the covariance c. Over 2000 draws, skk / c_kk ~ chi2_2000,
// and the correlation of the zero-mean pairs, through Fisher's transform
// atanh(r), is N(atanh(rho), 1 / (n - 3)) up to O(1 / n) corrections in the
// tails; the bound is 1.1 x its 2.5e-5 quantile (4.06 sd), a 10 % margin for
// those. False failure: 4 tails x 2.5e-5 = 1e-4. Power: a cross correlation
// off by 0.04 fails half the time (sd of r: (1 - rho^2) / sqrt(n) = 0.008).
TEST(ThermalFit, CoefficientCovarianceCarriesCrossParameterCorrelation) {
  const auto value = [](int j, double d) { return j == kKx ? 26 + 0.02 * d : 1 + 1e-3 * d; };
  ThermalOptions options;
  options.fixed_order = 1;
  options.inflate_by_chi2 = false;
  const ThermalModel ref = FitThermalModel(options, SyntheticFit(7, 0.02, -0.8, 1, value), nullptr);
  const int ik = ref.CoeffIndex(Sensor::kAccel, kKx, 0),
            ib = ref.CoeffIndex(Sensor::kAccel, kBx, 0);
  const Eigen::MatrixXd& c = ref.coeff_covariance[0];
  ASSERT_EQ(c.rows(), ref.NumCoeffs(Sensor::kAccel));
  EXPECT_TRUE(c.block(ik, ik, 2, 2).isApprox(ref.params[0][kKx].covariance, 1e-12));
  const double predicted = c(ik, ib) / std::sqrt(c(ik, ik) * c(ib, ib));
  double skk = 0, sbb = 0, skb = 0;
  const int draws = 2000;
  const uint64_t seed = testing::TestSeed(10);
  for (int t = 0; t < draws; ++t) {
    const ThermalModel m =
        FitThermalModel(options, SyntheticFit(7, 0.02, -0.8, seed + t, value), nullptr);
    const double dk = m.params[0][kKx].coeffs[0] - 26, db = m.params[0][kBx].coeffs[0] - 1;
    skk += dk * dk;
    sbb += db * db;
    skb += dk * db;
  }
  EXPECT_NEAR(predicted, -0.8, 1e-9);  // same design at every plateau: the correlation carries over
  const double tail = 2.5e-5;
  const double z = testing::NormalUpperQuantile(tail) / std::sqrt(draws - 3.0);
  EXPECT_NEAR(std::atanh(skb / std::sqrt(skk * sbb)), std::atanh(predicted), 1.1 * z);
  EXPECT_GT(skk / c(ik, ik), testing::ChiSquareLowerQuantile(tail, draws));
  EXPECT_LT(skk / c(ik, ik), testing::ChiSquareUpperQuantile(tail, draws));
}

// Heating to 85 then cooling to -27: the cooling branch has b_x 6 sigma-of-
// the-difference higher. Expected: b_x significant, the hysteresis z-scores of
// the other parameters standard normal.
std::vector<PlateauDirection> HeatCool(std::vector<double>* temps) {
  *temps = {-40, -15, 10, 35, 60, 85, 72, 47, 22, -3, -27};
  return PlateauDirections(*temps);
}

FitArtifact HysteresisFit(double offset, uint64_t seed) {
  std::vector<double> temps;
  const auto dirs = HeatCool(&temps);
  FitArtifact fit = SyntheticFit(
      static_cast<int>(temps.size()), 0.01, 0, seed, [](int, double d) { return 1 + 1e-3 * d; },
      dirs);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  for (size_t i = 0; i < temps.size(); ++i) {
    PlateauFit& p = fit.plateaus[i];
    p.temp_c = temps[i];
    for (int s = 0; s < 2; ++s) {
      for (int j = 0; j < kNumParams; ++j) {
        p.sensor[s].params[j] = 1 + 1e-3 * (temps[i] - 25) + 0.01 * normal(rng);
      }
      if (s == 0 && dirs[i] == PlateauDirection::kCooling) p.sensor[s].params[kBx] += offset;
    }
  }
  return fit;
}

TEST(ThermalFit, HysteresisIsDetectedAndReported) {
  ThermalOptions options;
  options.fixed_order = 1;
  ThermalSummary summary;
  // Difference of two linear fits on 6 and 5 plateaus at the overlap: sd
  // about 0.01 * sqrt(1/6 + 1/5) * (1..1.5) = 0.006..0.009; 0.06 is >= 6 sd.
  const ThermalModel m = FitThermalModel(options, HysteresisFit(0.06, 7), &summary);
  ASSERT_TRUE(m.hysteresis.has_value());
  const HysteresisReport& h = *m.hysteresis;
  EXPECT_EQ(h.heating_plateaus, (std::vector<int>{0, 1, 2, 3, 4, 5}));  // "first" joins heating
  EXPECT_EQ(h.cooling_plateaus, (std::vector<int>{6, 7, 8, 9, 10}));
  EXPECT_DOUBLE_EQ(h.overlap_min_c, -27);
  EXPECT_DOUBLE_EQ(h.overlap_max_c, 72);
  const ParamHysteresis& bx = h.params[0][kBx];
  EXPECT_TRUE(bx.significant);
  for (const HysteresisPoint& q : bx.points) EXPECT_NEAR(q.difference, -0.06, 5 * q.std_dev);
  EXPECT_EQ(summary.hysteresis_params, h.significant_params);
  EXPECT_GE(h.significant_params, 1);
  // The pooled model absorbs the offset into its band (chi2 inflation).
  EXPECT_GT(m.params[0][kBx].covariance(0, 0), 3 * m.params[0][kBy].covariance(0, 0));
  // Writing one branch: only its plateaus.
  options.branch = ThermalOptions::Branch::kCooling;
  const ThermalModel cool = FitThermalModel(options, HysteresisFit(0.06, 7), &summary);
  EXPECT_EQ(cool.branch, ModelBranch::kCooling);
  EXPECT_EQ(summary.model_plateaus, (std::vector<int>{6, 7, 8, 9, 10}));
  EXPECT_DOUBLE_EQ(cool.t_min_c, -27);
  EXPECT_NEAR(cool.params[0][kBx].coeffs[0], 1 + 0.06, 0.03);
}

// Without hysteresis the z-scores are standard normal (the branch fits'
// bands are right). With known variances (no chi2 inflation) and linear
// branch fits, each z is exactly N(0, 1); the z of one parameter at several
// temperatures are correlated, so the check takes one per parameter and
// sweep (the middle overlap temperature): over 200 sweeps x 24 independent
// parameters, sum z^2 ~ chi2_4800 (2 tails x 2.5e-5; a band 9 % too narrow
// or wide fails half the time). A false alarm (|z| > 4 at any of the 24 x T
// points) has per sweep probability q <= 24 T x 6.33e-5 (union bound), so the
// number of alarming sweeps is stochastically below Binomial(200, q); the
// bound is that binomial's 5e-5 upper quantile.
TEST(ThermalFit, HysteresisZScoresAreStandardNormalWithoutHysteresis) {
  ThermalOptions options;
  options.fixed_order = 1;
  options.inflate_by_chi2 = false;
  double sum_z2 = 0;
  int n = 0, alarms = 0, points = 0;
  const int sweeps = 200;
  const uint64_t seed = testing::TestSeed(100);
  for (int t = 0; t < sweeps; ++t) {
    const ThermalModel m = FitThermalModel(options, HysteresisFit(0, seed + t), nullptr);
    ASSERT_TRUE(m.hysteresis.has_value());
    alarms += m.hysteresis->significant_params > 0;
    for (const auto& sensor : m.hysteresis->params) {
      for (const ParamHysteresis& p : sensor) {
        ASSERT_FALSE(p.points.empty());
        points = static_cast<int>(p.points.size());
        const double z = p.points[p.points.size() / 2].z;
        sum_z2 += z * z;
        ++n;
      }
    }
  }
  EXPECT_GT(sum_z2, testing::ChiSquareLowerQuantile(2.5e-5, n)) << std::sqrt(sum_z2 / n);
  EXPECT_LT(sum_z2, testing::ChiSquareUpperQuantile(2.5e-5, n)) << std::sqrt(sum_z2 / n);
  const double q = std::min(1.0, 2 * kNumParams * points * std::erfc(4 / std::sqrt(2.0)) / 2);
  int bound = 0;
  while (testing::BinomialUpperTail(sweeps, q, bound) > 5e-5) ++bound;
  EXPECT_LT(alarms, bound) << "q = " << q;
}

TEST(ThermalFit, ModelWithReportsRoundTripsByteIdentically) {
  ThermalOptions options;
  options.fixed_order = 1;
  ThermalModel m = FitThermalModel(options, HysteresisFit(0.06, 7), nullptr);
  JointReport j;
  j.mode = JointMode::kReferenceFree;
  j.gauge_fixed = {"alpha_xy", "alpha_xz", "alpha_yx"};
  j.plateaus = 11;
  j.poses = 27;
  j.sensor[0].status = "converged";
  j.sensor[0].chi2 = 123.25;
  j.sensor[1].covariance_scale = 1.5;
  j.sensor[1].selection = JointOrderRule::kJointAic;
  m.joint = j;
  m.method = ModelMethod::kJoint;
  const std::string text = FormatModel(m);
  const ThermalModel back = ParseModel(text, "m.json");
  EXPECT_EQ(FormatModel(back), text);
  ASSERT_TRUE(back.hysteresis && back.joint);
  EXPECT_EQ(back.joint->gauge_fixed.size(), 3u);
  EXPECT_EQ(back.joint->sensor[0].selection, JointOrderRule::kUnrecorded);
  EXPECT_EQ(back.joint->sensor[1].selection, JointOrderRule::kJointAic);
  EXPECT_EQ(back.coeff_covariance[1], m.coeff_covariance[1]);
  // An older model artifact without the appended fields still reads.
  std::string old = text.substr(0, text.find(",\n \"method\"")) + "\n}\n";
  const ThermalModel legacy = ParseModel(old, "old.json");
  EXPECT_EQ(legacy.method, ModelMethod::kTwoStage);
  EXPECT_FALSE(legacy.hysteresis.has_value());
  EXPECT_EQ(legacy.coeff_covariance[0].size(), 0);
}

TEST(Compensator, PropagatedBandMatchesTheCoefficientCovariance) {
  // Band of the calibrated b_x term: d(out_x)/d(b_x) = -1/k_x at T, so with
  // only b_x uncertain the x variance is var(b_x(dT)) / k_x^2.
  ThermalModel m;
  m.t_min_c = -40;
  m.t_max_c = 85;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      m.params[s][i].order = 1;
      m.params[s][i].coeffs = {i < 3 ? 10.0 : 0.0, 0.0};
      m.params[s][i].covariance = Eigen::Matrix2d::Zero();
    }
  }
  m.params[0][kBx].covariance << 4e-4, 1e-6, 1e-6, 1e-7;
  const Compensator c(m);
  const Eigen::Matrix3d cov = c.ApplyCovariance(Sensor::kAccel, Eigen::Vector3d(10, 0, 0), 45);
  const double var = m.params[0][kBx].StdDev(20) * m.params[0][kBx].StdDev(20) / 100;
  EXPECT_NEAR(cov(0, 0), var, 1e-15);
  EXPECT_NEAR(cov(1, 1), 0, 1e-18);
}

}  // namespace
}  // namespace chambercal
