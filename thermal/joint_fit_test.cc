#include "thermal/joint_fit.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

#include "core/error.h"
#include "thermal/evaluation.h"
#include "thermal/thermal_fit.h"
#include "thermal/thermal_test_util.h"

namespace chambercal {
namespace {

using testing::CurveAccumulator;

TEST(UpperTriangularGauge, SameOutputInTheRotatedFrame) {
  SensorParams p;
  p.k << 26.1, 25.8, 26.4;
  p.b << 3, -5, 8;
  p.alpha << 0.004, -0.007, 0.002, 0.006, -0.003, 0.005;
  Eigen::Matrix3d r;
  const SensorParams q = UpperTriangularGauge(p, &r);
  EXPECT_EQ(q.alpha[0], 0.0);
  EXPECT_EQ(q.alpha[1], 0.0);
  EXPECT_EQ(q.alpha[2], 0.0);
  EXPECT_NEAR((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 0, 1e-14);
  EXPECT_NEAR(r.determinant(), 1, 1e-14);
  for (const Eigen::Vector3d& s : {Eigen::Vector3d(9.8, 0, 0), Eigen::Vector3d(1, -2, 9)}) {
    // y = K inv(T) s = K' inv(T') (R s), to round-off of counts ~ 1e-12.
    EXPECT_NEAR((p.Predict(s) - q.Predict(r * s)).norm(), 0, 1e-11);
  }
}

// The CHOLMOD coefficient block of inv(J^T J) equals the dense inverse of
// the Schur complement of the nuisance block (block-sparse J: 4 dense
// coefficient columns, 2 nuisance columns per 3 rows).
TEST(CoefficientCovarianceFromJacobian, MatchesTheDenseSchurComplement) {
  std::mt19937_64 rng(2);
  std::normal_distribution<double> normal;
  const int blocks = 30, nc = 4, n = nc + 2 * blocks;
  Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(3 * blocks, n);
  for (int b = 0; b < blocks; ++b) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < nc; ++c) dense(3 * b + r, c) = normal(rng) * std::pow(10.0, c);
      dense(3 * b + r, nc + 2 * b) = 1e-3 * normal(rng);
      dense(3 * b + r, nc + 2 * b + 1) = 1e-3 * normal(rng);
    }
  }
  const Eigen::SparseMatrix<double> sparse = dense.sparseView();
  const Eigen::MatrixXd cov = CoefficientCovarianceFromJacobian(sparse, nc);
  const Eigen::MatrixXd h = dense.transpose() * dense;
  const Eigen::MatrixXd hcc = h.topLeftCorner(nc, nc), hca = h.topRightCorner(nc, n - nc);
  const Eigen::MatrixXd haa = h.bottomRightCorner(n - nc, n - nc);
  const Eigen::MatrixXd schur = hcc - hca * haa.ldlt().solve(hca.transpose());
  const Eigen::MatrixXd expected = schur.inverse();
  EXPECT_LT((cov - expected).norm(), 1e-9 * expected.norm());
  // A nuisance column that never enters: refused, not a silent inverse.
  Eigen::MatrixXd bad = dense;
  bad.col(n - 1).setZero();
  EXPECT_THROW(CoefficientCovarianceFromJacobian(bad.sparseView(), nc), Error);
}

// Independent coefficients with equal errors (H = I / sigma^2): the
// marginal likelihood of a group of n estimates, iid N(0, sigma^2 + tau^2),
// is maximised at tau^2 = mean(c^2) - sigma^2 (0 when that is negative),
// and the posterior mean is c tau^2 / (tau^2 + sigma^2). Tolerance: the
// golden-section search stops at 0.002 decades of tau^2 (0.5 %). A free
// coefficient (group -1) keeps its estimate, and the posterior mean for a
// correlated H is the ridge solution inv(H + L) H c at the returned scales.
TEST(EmpiricalBayesShrinkage, MatchesTheClosedFormForIndependentCoefficients) {
  const double sigma2 = 2.5;
  // Group 0: 8 coefficients with mean square 4 sigma^2 (tau^2 = 3 sigma^2);
  // group 1: 6 with mean square 0.5 sigma^2 (tau = 0); one free.
  std::vector<double> c0 = {3, -3, 3, -3, 3, -3, 3, -3}, c1 = {0.5, -0.5, 1.5, -1, 0, 0.5};
  double ms1 = 0;
  for (double& v : c0) v *= std::sqrt(4 * sigma2) / 3;
  for (double v : c1) ms1 += v * v / c1.size();
  for (double& v : c1) v *= std::sqrt(0.5 * sigma2 / ms1);
  const int n = 15;
  Eigen::VectorXd c(n);
  std::vector<int> group(n);
  for (int i = 0; i < 8; ++i) c[i] = c0[i], group[i] = 0;
  for (int i = 0; i < 6; ++i) c[8 + i] = c1[i], group[8 + i] = 1;
  c[14] = 7;
  group[14] = -1;
  const Eigen::MatrixXd h = Eigen::MatrixXd::Identity(n, n) / sigma2;
  const ShrinkageResult r = EmpiricalBayesShrinkage(h, c, group);
  ASSERT_EQ(r.prior_variance.size(), 2u);
  EXPECT_NEAR(r.prior_variance[0], 3 * sigma2, 0.005 * 3 * sigma2);
  EXPECT_EQ(r.prior_variance[1], 0.0);
  EXPECT_NEAR(r.error_variance[0], sigma2, 1e-12);
  const double f = r.prior_variance[0] / (r.prior_variance[0] + sigma2);
  for (int i = 0; i < 8; ++i) {
    EXPECT_NEAR(r.mean[i], f * c[i], 1e-12);
    EXPECT_NEAR(r.covariance(i, i), f * sigma2, 1e-12);
  }
  for (int i = 8; i < 14; ++i) EXPECT_EQ(r.mean[i], 0.0);
  EXPECT_NEAR(r.mean[14], 7, 1e-12);
  EXPECT_NEAR(r.effective_coefficients, 8 * f + 1, 1e-12);

  // Correlated information: the mean is the ridge solution at the scales.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal;
  Eigen::MatrixXd a(40, n);
  for (int i = 0; i < a.rows(); ++i) {
    for (int j = 0; j < n; ++j) a(i, j) = normal(rng);
  }
  const Eigen::MatrixXd hc = a.transpose() * a;
  const ShrinkageResult q = EmpiricalBayesShrinkage(hc, 3 * c, group);
  std::vector<int> keep;
  for (int i = 0; i < n; ++i) {
    if (group[i] < 0 || q.prior_variance[group[i]] > 0) keep.push_back(i);
  }
  Eigen::MatrixXd p(keep.size(), keep.size());
  Eigen::VectorXd g(keep.size());
  const Eigen::VectorXd full = hc * (3 * c);
  for (size_t x = 0; x < keep.size(); ++x) {
    g[x] = full[keep[x]];
    for (size_t y = 0; y < keep.size(); ++y) p(x, y) = hc(keep[x], keep[y]);
    if (group[keep[x]] >= 0) p(x, x) += 1 / q.prior_variance[group[keep[x]]];
  }
  const Eigen::VectorXd expected = p.ldlt().solve(g);
  for (size_t x = 0; x < keep.size(); ++x) {
    EXPECT_NEAR(q.mean[keep[x]], expected[x], 1e-9 * expected.norm());
  }
}

struct Case {
  testing::Sweep sweep;
  FitArtifact fit;
  ThermalModel two_stage;
};

Case MakeCase(uint64_t noise_seed, int plateaus = 10, int samples = 200, double drift_c = 0) {
  Case c;
  std::vector<double> temps = testing::TenPlateaus();
  if (plateaus != 10) {
    temps.clear();
    for (int i = 0; i < plateaus; ++i) temps.push_back(-40 + 125.0 * i / (plateaus - 1));
  }
  c.sweep = drift_c > 0 ? testing::SimulateDriftSweep(3, noise_seed, temps, samples, drift_c)
                        : testing::SimulateSweep(3, noise_seed, temps, samples);
  c.fit = testing::FitSweep(c.sweep.plateaus);
  c.two_stage = FitThermalModel(ThermalOptions{}, c.fit, nullptr);
  return c;
}

TEST(JointFit, AnalyticJacobianMatchesFiniteDifferences) {
  const Case c = MakeCase(5, 4, 50);
  for (JointOptions::Mode mode :
       {JointOptions::Mode::kKnownOrientation, JointOptions::Mode::kReferenceFree}) {
    JointOptions o;
    o.mode = mode;
    o.solver.check_derivatives = true;
    o.grow_orders = false;
    JointSummary s;
    RefineThermalModel(o, c.sweep.plateaus, &c.fit, c.two_stage, &s);
    for (Sensor sensor : kSensors) {
      EXPECT_EQ(s.sensor[static_cast<int>(sensor)].derivative_check_errors, 0)
          << JointModeName(s.mode) << " " << SensorName(sensor);
    }
    if (mode == JointOptions::Mode::kReferenceFree) {
      EXPECT_EQ(s.sensor[0].nuisance, 2 * s.sensor[0].poses);
      EXPECT_EQ(s.sensor[1].nuisance, 0);
    }
  }
}

TEST(JointFit, UsesTheSelectedPosesAndChecksTheArtifacts) {
  const Case c = MakeCase(6, 3, 50);
  JointSummary s;
  RefineThermalModel(JointOptions{}, c.sweep.plateaus, &c.fit, c.two_stage, &s);
  EXPECT_EQ(s.sensor[0].poses, 3 * 14);  // even ids train
  JointOptions all;
  all.poses = JointOptions::PoseSelection::kAll;
  const ThermalModel m = RefineThermalModel(all, c.sweep.plateaus, &c.fit, c.two_stage, &s);
  EXPECT_EQ(s.sensor[0].poses, 3 * 27);
  EXPECT_EQ(m.method, ModelMethod::kJoint);
  ASSERT_TRUE(m.joint.has_value());
  EXPECT_EQ(m.joint->sensor[0].residuals, 3 * 3 * 27);
  EXPECT_EQ(m.joint->mode, JointMode::kKnownOrientation);
  // The fit of another sweep does not match.
  FitArtifact other = c.fit;
  other.plateaus[1].sensor[0].residuals.pop_back();
  EXPECT_THROW(RefineThermalModel(JointOptions{}, c.sweep.plateaus, &other, c.two_stage, nullptr),
               Error);
  ThermalModel si_model = c.two_stage;
  si_model.units[0] = "m/s^2";
  EXPECT_THROW(RefineThermalModel(JointOptions{}, c.sweep.plateaus, &c.fit, si_model, nullptr),
               Error);
  JointOptions one;
  one.plateaus = {0};
  EXPECT_THROW(RefineThermalModel(one, c.sweep.plateaus, &c.fit, c.two_stage, nullptr), Error);
}

// A start whose gyro b_x polynomial is a constant although the truth drifts
// by ~5 deg/s over the range: the empirical-Bayes shrinkage (from the cubic)
// and the joint AIC selection (with and without model averaging) raise it
// to the cubic the truth has, and so does the score growth; without order
// selection it stays constant.
TEST(JointFit, RaisesAnOrderTheDataDemand) {
  Case c = MakeCase(7, 6, 100);
  ThermalOptions to;
  std::array<std::array<int, kNumParams>, 2> orders;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) orders[s][i] = c.two_stage.params[s][i].order;
  }
  orders[1][kBx] = 0;
  to.orders = orders;
  const ThermalModel start = FitThermalModel(to, c.fit, nullptr);
  ASSERT_EQ(start.params[1][kBx].order, 0);
  JointOptions averaged;
  averaged.selection = JointOptions::Selection::kJointAic;
  JointOptions selected = averaged;
  selected.average_models = false;
  JointOptions growth;
  growth.selection = JointOptions::Selection::kScoreGrowth;
  const std::vector<std::pair<JointOptions, std::string>> rules = {
      {JointOptions{}, "empirical_bayes"},
      {averaged, "joint_aic_average"},
      {selected, "joint_aic"},
      {growth, "score_growth"}};
  for (const auto& [o, name] : rules) {
    JointSummary s;
    const ThermalModel grown = RefineThermalModel(o, c.sweep.plateaus, &c.fit, start, &s);
    EXPECT_EQ(grown.params[1][kBx].order, 3);
    EXPECT_GE(s.sensor[1].order_increases, 1);
    ASSERT_TRUE(grown.joint);
    EXPECT_EQ(JointOrderRuleName(grown.joint->sensor[1].selection), name);  // model.json says which rule ran
  }
  JointOptions fixed;
  fixed.grow_orders = false;
  const ThermalModel kept = RefineThermalModel(fixed, c.sweep.plateaus, &c.fit, start, nullptr);
  EXPECT_EQ(kept.params[1][kBx].order, 0);
  EXPECT_EQ(kept.joint->sensor[1].selection, JointOrderRule::kStart);
}

// The joint AIC selection evaluates chi2 on the linearisation at the
// largest model and searches stepwise from the start's orders, so the
// selected model, re-solved, has an AIC (chi2 + 2 x coefficients) no larger
// than the start's orders re-solved (the search only accepts moves that
// lower it). Tolerance 0.05: the chi2 error of the linearisation (the model
// is bilinear in the small misalignments; observed < 1e-3 on these sweeps).
// Also: from a start with every parameter cubic (over-fitted: the truth
// has linear misalignments) the search lowers orders.
TEST(JointFit, JointAicSelectionLowersTheAic) {
  for (int seed = 0; seed < 3; ++seed) {
    const Case c = MakeCase(40 + seed);
    JointOptions fixed;
    fixed.grow_orders = false;
    JointOptions selected;
    selected.selection = JointOptions::Selection::kJointAic;
    selected.average_models = false;
    JointSummary sf, ss;
    RefineThermalModel(fixed, c.sweep.plateaus, &c.fit, c.two_stage, &sf);
    RefineThermalModel(selected, c.sweep.plateaus, &c.fit, c.two_stage, &ss);
    for (int si = 0; si < 2; ++si) {
      const double aic_fixed = sf.sensor[si].chi2 + 2.0 * sf.sensor[si].coefficients;
      const double aic_selected = ss.sensor[si].chi2 + 2.0 * ss.sensor[si].coefficients;
      EXPECT_LE(aic_selected, aic_fixed + 0.05) << seed << " " << si;
    }
    ThermalOptions cubic;
    cubic.fixed_order = 3;
    const ThermalModel start = FitThermalModel(cubic, c.fit, nullptr);
    RefineThermalModel(selected, c.sweep.plateaus, &c.fit, start, &ss);
    EXPECT_GE(ss.sensor[0].order_decreases + ss.sensor[1].order_decreases, 1) << seed;
    EXPECT_EQ(ss.sensor[0].order_increases + ss.sensor[1].order_increases, 0) << seed;
  }
}

// Monte-Carlo over noise seeds on one simulated unit with cubic truth
// (10 plateaus x 27 poses, 2 s per pose): at 0.5 degC steps across the range
// the compensated error (+-1 g, +-100 deg/s on each axis) of the two-stage
// and the joint model is within 1.2x the model's own propagated 1-sigma band,
// and the joint model is at least as accurate as the two-stage one.
//
// Tolerances: 30 seeds x 6 inputs (~3 independent per axis) give the RMS
// error at one temperature a relative standard error of 1/sqrt(2 x 90) =
// 7.5 %; over the whole curve (~4 independent temperature regions) 3.7 %.
// So the curve RMS must be within 1.2 x (1 + 3 x 0.037) = 1.33 x the band
// RMS and above 0.8 / 1.11 = 0.72 (a band inflated to pass would fail), and
// the curve maximum within 1.2 x (1 + 3 x 0.075) = 1.47 x the band maximum.
// The 100-seed study (thermal_accuracy_study) measures the ratios
// themselves: <= 1.12 (two-stage) and <= 1.20 (joint).
//
// Also against the error the noise alone causes (issue #5's reference): the
// oracle, the same data and pipeline with every polynomial at its true order
// and no selection (joint maximum likelihood). The requirement is a joint
// error curve within 1.2 x the oracle's. The paired ratio (same data) is far
// less noisy than either curve: over 5 disjoint 30-seed blocks the default
// (empirical-Bayes) ratio was 0.94-1.04 (RMS over temperature) and
// 0.86-1.08 (maximum), standard deviations ~0.03 and ~0.05. Bounds: the
// requirement 1.2 for the RMS ratio (7 standard deviations above what the
// default measures), 1.2 + 3 x 0.05 = 1.35 for the maximum.
TEST(JointFit, CompensatedErrorIsWithinTheNoiseBand) {
  const int seeds = 30;
  std::array<CurveAccumulator, 2> two, joint, oracle;
  std::array<double, 2> d_sum{0, 0}, d_sq{0, 0};
  for (int seed = 0; seed < seeds; ++seed) {
    const Case c = MakeCase(100 + seed);
    const ThermalModel j =
        RefineThermalModel(JointOptions{}, c.sweep.plateaus, &c.fit, c.two_stage, nullptr);
    ThermalOptions true_orders;
    true_orders.orders = testing::TrueOrders(c.sweep.truth);
    JointOptions no_selection;
    no_selection.grow_orders = false;
    const ThermalModel o =
        RefineThermalModel(no_selection, c.sweep.plateaus, &c.fit,
                           FitThermalModel(true_orders, c.fit, nullptr), nullptr);
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      const AccuracyCurve c2 = CompareWithTruth(c.two_stage, c.sweep.truth, s, AccuracyOptions{});
      const AccuracyCurve cj = CompareWithTruth(j, c.sweep.truth, s, AccuracyOptions{});
      two[si].Add(c2);
      joint[si].Add(cj);
      oracle[si].Add(CompareWithTruth(o, c.sweep.truth, s, AccuracyOptions{}));
      const double d = cj.RmsError().squaredNorm() - c2.RmsError().squaredNorm();
      d_sum[si] += d;
      d_sq[si] += d * d;
    }
  }
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    for (const auto* acc : {&two[si], &joint[si]}) {
      const char* name = acc == &two[si] ? "two-stage" : "joint";
      for (int a = 0; a < 3; ++a) {
        const double rms_ratio = acc->RmsError()[a] / acc->RmsBand()[a];
        const double max_ratio = acc->MaxError()[a] / acc->MaxBand()[a];
        EXPECT_LT(rms_ratio, 1.33) << name << " " << SensorName(s) << " axis " << a;
        EXPECT_GT(rms_ratio, 0.72) << name << " " << SensorName(s) << " axis " << a;
        EXPECT_LT(max_ratio, 1.47) << name << " " << SensorName(s) << " axis " << a;
      }
    }
    for (int a = 0; a < 3; ++a) {
      EXPECT_LT(joint[si].RmsError()[a], 1.2 * oracle[si].RmsError()[a])
          << SensorName(s) << " axis " << a;
      EXPECT_LT(joint[si].MaxError()[a], 1.35 * oracle[si].MaxError()[a])
          << SensorName(s) << " axis " << a;
    }
    // Paired over seeds: the joint model's mean squared error is not
    // significantly larger (2 standard errors of the paired mean).
    const double mean = d_sum[si] / seeds;
    const double se = std::sqrt(std::max(0.0, d_sq[si] / seeds - mean * mean) / (seeds - 1));
    EXPECT_LT(mean, 2 * se) << SensorName(s);
  }
}

// 3 degC drift through every tumble: the two-stage model (every pose at the
// plateau's mean temperature) is biased several times beyond its band; the
// joint model (each pose at its own temperature) is not. Observed with 50
// seeds: two-stage error 2-4x the joint's. 8 seeds: bound 0.5x.
// The gyro's g-sensitivity is estimated: the drift reads partly as K_g in
// each plateau fit, and the joint refinement, which refines K_g with the
// bias, must not inherit that error.
TEST(JointFit, ModelsDriftWithinAPlateau) {
  const int seeds = 8;
  std::array<CurveAccumulator, 2> two, joint;
  for (int seed = 0; seed < seeds; ++seed) {
    const Case c = MakeCase(300 + seed, 10, 200, 3.0);
    const ThermalModel j =
        RefineThermalModel(JointOptions{}, c.sweep.plateaus, &c.fit, c.two_stage, nullptr);
    for (Sensor s : kSensors) {
      two[static_cast<int>(s)].Add(
          CompareWithTruth(c.two_stage, c.sweep.truth, s, AccuracyOptions{}));
      joint[static_cast<int>(s)].Add(CompareWithTruth(j, c.sweep.truth, s, AccuracyOptions{}));
    }
  }
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    EXPECT_LT(joint[si].RmsError().norm(), 0.5 * two[si].RmsError().norm()) << SensorName(s);
    // 8 seeds: curve-RMS standard error 1/sqrt(2 x 24 x 4) = 7 %, bound
    // 1.2 x (1 + 3 x 0.07) = 1.45.
    EXPECT_LT(joint[si].RmsError().norm(), 1.45 * joint[si].RmsBand().norm()) << SensorName(s);
  }
}

// Reference-free: per-pose gravity directions as unknowns (2 per pose), the
// accelerometer in the upper-triangular gauge. Compared with the truth in
// the same gauge, the error is within the propagated band (10 seeds:
// curve-RMS standard error 1/sqrt(2 x 30 x 4) = 6.5 %, bounds
// 1.2 x 1.2 = 1.44 and 0.8 / 1.2 = 0.67). The gyroscope refines only its
// bias, from the static poses, and keeps the start's other polynomials.
TEST(JointFit, ReferenceFreeRecoversTheModelInItsGauge) {
  const int seeds = 10;
  CurveAccumulator accel, gyro;
  for (int seed = 0; seed < seeds; ++seed) {
    const Case c = MakeCase(500 + seed);
    JointOptions o;
    o.mode = JointOptions::Mode::kReferenceFree;
    JointSummary s;
    const ThermalModel m = RefineThermalModel(o, c.sweep.plateaus, &c.fit, c.two_stage, &s);
    ASSERT_TRUE(m.joint.has_value());
    EXPECT_EQ(m.joint->gauge_fixed, (std::vector<std::string>{"alpha_xy", "alpha_xz", "alpha_yx"}));
    for (int j : {kAlphaXY, kAlphaXZ, kAlphaYX}) {
      EXPECT_EQ(m.params[0][j].coeffs, std::vector<double>{0.0});
    }
    AccuracyOptions gauge;
    gauge.upper_triangular_gauge = true;
    accel.Add(CompareWithTruth(m, c.sweep.truth, Sensor::kAccel, gauge));
    gyro.Add(CompareWithTruth(m, c.sweep.truth, Sensor::kGyro, AccuracyOptions{}));
    // Training poses that do not turn: ids 0 2 4 12 14 16 18 26 of each plateau.
    EXPECT_EQ(s.sensor[1].poses, 10 * 8);
    EXPECT_EQ(s.sensor[1].coefficients,
              static_cast<int>(m.params[1][kBx].coeffs.size() + m.params[1][kBy].coeffs.size() +
                               m.params[1][kBz].coeffs.size()));
    for (int j : {kKx, kAlphaYZ}) EXPECT_EQ(m.params[1][j].coeffs, c.two_stage.params[1][j].coeffs);
  }
  for (const CurveAccumulator* acc : {&accel, &gyro}) {
    for (int a = 0; a < 3; ++a) {
      const double ratio = acc->RmsError()[a] / acc->RmsBand()[a];
      EXPECT_LT(ratio, 1.44) << (acc == &accel ? "accel " : "gyro ") << a;
      EXPECT_GT(ratio, 0.67) << (acc == &accel ? "accel " : "gyro ") << a;
    }
  }
}

// The two-stage span guard holds for the joint refinement too: plateaus at
// 24..27 degC (span 3 < 5 degC) refuse a polynomial start (here one the
// two-stage stage was told to make with min_span_c = 0), and a start labelled
// "constant" stays constant (order 0 for all 24 parameters, although order
// growth is on and 4 plateaus would allow a quadratic), also from one plateau.
TEST(JointFit, RespectsTheSpanGuard) {
  const testing::Sweep sweep = testing::SimulateSweep(3, 41, {24, 25, 26, 27}, 50);
  const FitArtifact fit = testing::FitSweep(sweep.plateaus);
  ThermalOptions loose;
  loose.min_span_c = 0;
  const ThermalModel polynomial = FitThermalModel(loose, fit, nullptr);
  try {
    RefineThermalModel(JointOptions{}, sweep.plateaus, &fit, polynomial, nullptr);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(e.message().find("spanning 3 degC"), std::string::npos) << e.message();
  }
  // A narrower limit lets it through.
  JointOptions narrow;
  narrow.min_span_c = 2;
  EXPECT_EQ(RefineThermalModel(narrow, sweep.plateaus, &fit, polynomial, nullptr).method,
            ModelMethod::kJoint);

  ThermalOptions constant;
  constant.allow_constant = true;
  const ThermalModel start = FitThermalModel(constant, fit, nullptr);
  ASSERT_EQ(start.method, ModelMethod::kConstant);
  for (const std::vector<int>& used : {std::vector<int>{}, std::vector<int>{2}}) {
    JointOptions o;
    o.plateaus = used;
    JointSummary s;
    const ThermalModel m = RefineThermalModel(o, sweep.plateaus, &fit, start, &s);
    EXPECT_EQ(m.method, ModelMethod::kConstant);
    EXPECT_EQ(s.plateaus, used.empty() ? 4 : 1);
    for (int si = 0; si < 2; ++si) {
      EXPECT_EQ(s.sensor[si].order_increases, 0);
      for (int j = 0; j < kNumParams; ++j) EXPECT_EQ(m.params[si][j].order, 0) << si << " " << j;
    }
    // The refined constants agree with the plateau means within their band.
    for (int j = 0; j < kNumParams; ++j) {
      const ParamPolynomial& a = m.params[0][j];
      const ParamPolynomial& b = start.params[0][j];
      if (b.covariance(0, 0) == 0) continue;
      EXPECT_LT(std::abs(a.coeffs[0] - b.coeffs[0]),
                5 * std::sqrt(b.covariance(0, 0) * (used.empty() ? 1.0 : 4.0)))
          << ParamNames()[j];
    }
  }
}

}  // namespace
}  // namespace chambercal
