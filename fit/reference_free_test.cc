#include "fit/reference_free.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "core/pose_plan.h"
#include "fit/testing/synthetic.h"
#include "tests/stat_util.h"

namespace chambercal {
namespace {

using testing::OrientationsFromPlan;
using testing::SimulateReferenceFree;
using testing::SyntheticOptions;

constexpr double kG = 9.80665;

SensorParams TruthGyro() {
  SensorParams p;
  p.k = Eigen::Vector3d(830.1, 815.7, 826.4);
  p.b = Eigen::Vector3d(-40.0, 25.0, 61.0);
  p.alpha << -0.003, 0.007, 0.002, -0.004, 0.006, 0.001;
  return p;
}
SensorParams Nominal(double k) {
  SensorParams p;
  p.k = Eigen::Vector3d::Constant(k);
  return p;
}
std::array<std::optional<SensorParams>, 2> Nominals() { return {Nominal(26.1), Nominal(823.6)}; }

// ADXL345 at 290 ug/sqrt(Hz), ITG-3200 at 0.03 deg/s/sqrt(Hz), 100 Hz.
SyntheticOptions NoisyOptions() {
  SyntheticOptions o;
  o.gravity_mps2 = kG;
  o.accel_sigma = Eigen::Vector3d::Constant(290e-6 * kG * 10 * 26.1);
  o.gyro_sigma = Eigen::Vector3d::Constant(0.03 * 3.14159265358979 / 180 * 10 * 823.6);
  return o;
}
SyntheticOptions ExactOptions() {
  SyntheticOptions o;
  o.gravity_mps2 = kG;
  o.round_to_counts = false;
  return o;
}

// Truth in the accelerometer's gauge frame: what the fit must return.
std::array<SensorParams, 2> GaugeTruth() {
  const Eigen::Matrix3d r = AccelGaugeFromPlatform(testing::ExampleAccel());
  return {InFrame(testing::ExampleAccel(), r), InFrame(TruthGyro(), r)};
}

TEST(ReferenceFree, GaugeFrameHasTheStatedZeros) {
  const auto truth = GaugeTruth();
  for (int i : kAccelGaugeFixed) EXPECT_NEAR(truth[0].alpha[i - kAlphaXY], 0, 1e-15);
  // The model is unchanged up to the rotation of its input.
  const Eigen::Matrix3d r = AccelGaugeFromPlatform(testing::ExampleAccel());
  const Eigen::Vector3d s(1.0, -2.0, 9.0);
  EXPECT_LT((truth[0].Predict(r * s) - testing::ExampleAccel().Predict(s)).norm(), 1e-12);
  EXPECT_LT((truth[1].Predict(r * s) - TruthGyro().Predict(s)).norm(), 1e-10);
}

// Noise-free samples: the estimate must be the gauge-frame truth to the
// integration error of the trapezoidal rule on the quintic turn profile
// (relative ~ (1/L)^4 for L ~ 100-200 samples per turn, < 1e-8).
TEST(ReferenceFree, RecoversExactParametersWithAndWithoutNominal) {
  const auto orient = OrientationsFromPlan(DefaultPosePlan(100), 3);
  const auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, ExactOptions(), 1);
  const auto truth = GaugeTruth();
  for (bool with_nominal : {true, false}) {
    const auto nominal = with_nominal ? Nominals() : std::array<std::optional<SensorParams>, 2>{};
    const ReferenceFreeResult r =
        FitReferenceFree(StaticFitOptions{}, ReferenceFreeOptions{}, sim.data, nominal, {});
    for (int s = 0; s < 2; ++s) {
      EXPECT_TRUE(r.fit[s].converged) << r.solver[s].BriefReport();
      const ParamVector want = truth[s].ToVector(), got = r.fit[s].params;
      for (int i = 0; i < kNumParams; ++i) {
        const double scale = i < 3 ? want[i] : (i < 6 ? want[i - 3 + 0] : 1.0);
        EXPECT_NEAR(got[i], want[i], 1e-7 * std::abs(scale))
            << SensorName(static_cast<Sensor>(s)) << " " << ParamNames()[i] << " nominal "
            << with_nominal << " start " << r.start;
      }
    }
    EXPECT_LT(r.fit[0].rms_train, 1e-6);  // mg
    EXPECT_EQ(r.fit[0].fixed_params.size(), 3u);
    EXPECT_FALSE(r.fit[0].gauge.empty());
  }
}

TEST(ReferenceFree, DerivativeCheckPasses) {
  const auto orient = OrientationsFromPlan(DefaultPosePlan(100), 4);
  const auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, NoisyOptions(), 2);
  StaticFitOptions o;
  o.solver.check_derivatives = true;
  const ReferenceFreeResult r =
      FitReferenceFree(o, ReferenceFreeOptions{}, sim.data, Nominals(), {});
  EXPECT_EQ(r.solver[0].derivative_check_errors, 0);
  EXPECT_EQ(r.solver[1].derivative_check_errors, 0);
}

// The accelerometer's bound from the norm residuals equals the Schur
// complement of the full model with the per-pose gravity directions as
// nuisance parameters (they are the same to first order; evaluated at the
// same point they agree to rounding).
TEST(ReferenceFree, NormBoundEqualsSchurComplementBound) {
  const auto orient = OrientationsFromPlan(DefaultPosePlan(100), 5);
  const auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, ExactOptions(), 3);
  const SyntheticOptions so = NoisyOptions();
  const std::array<std::optional<Eigen::Matrix3d>, 2> noise = {
      Eigen::Matrix3d(so.accel_sigma.cwiseAbs2().asDiagonal()),
      Eigen::Matrix3d(so.gyro_sigma.cwiseAbs2().asDiagonal())};
  // The sequential estimator reports the norm bound.
  ReferenceFreeOptions sequential;
  sequential.joint = false;
  const ReferenceFreeResult r =
      FitReferenceFree(StaticFitOptions{}, sequential, sim.data, Nominals(), noise);
  for (int i : AccelGaugeFree()) {
    EXPECT_NEAR(r.bound.accel(i, i) / r.fit[0].crb(i, i), 1.0, 1e-9) << ParamNames()[i];
    // The joint bound can only be tighter.
    EXPECT_LE(r.bound.accel_joint(i, i), r.bound.accel(i, i) * (1 + 1e-9)) << ParamNames()[i];
  }
  for (int i = 0; i < kNumParams; ++i) EXPECT_GT(r.fit[1].crb(i, i), 0) << ParamNames()[i];
}

// The joint refinement on simulated plateaus with the even/odd split (the
// test statics enter through their direction only): its error is at the
// bound of that data (ReferenceFreeBound::*_joint_split), and its reported
// standard deviation is that bound. Tolerances: the estimate is efficient
// to first order (its variance exceeds the bound by the relative parameter
// error, < 1e-3), so over 60 trials sum (e_i^2 / bound_ii) ~ chi2_60 for each
// parameter, checked against its upper quantile at 5e-5 / (free
// parameters). The reported standard deviation is the inverse Gauss-Newton
// information with the pooled sample covariance; the bound is at the truth
// with the simulated noise (sigma^2 + 1/12 count^2 of rounding): the pooled
// variance over 27 x 399 degrees of freedom has relative sd 1.4 %, and
// 60 trials x 2 sensors x 3 axes of those stay within 5.3 sd (P 5e-5, union
// bound), 7.3 %: 3.7 % in the standard deviation, plus < 0.1 % for
// evaluating at the estimate: 3.8 %. On this plan the training statics
// alone determine the accelerometer's shape poorly, and the joint bound is
// below half the norm bound's variance for its scales and biases: there the
// joint estimate's mean squared error must be below the sequential one's.
TEST(ReferenceFree, JointRefinementReachesItsBound) {
  const auto orient = OrientationsFromPlan(DefaultPosePlan(100), 11);
  const auto truth = GaugeTruth();
  SyntheticOptions so = NoisyOptions();
  so.even_odd_split = true;
  const std::array<std::optional<Eigen::Matrix3d>, 2> noise = {
      Eigen::Matrix3d((so.accel_sigma.cwiseAbs2().array() + 1.0 / 12).matrix().asDiagonal()),
      Eigen::Matrix3d((so.gyro_sigma.cwiseAbs2().array() + 1.0 / 12).matrix().asDiagonal())};
  ReferenceFreeOptions joint, sequential;
  joint.joint = true;
  sequential.joint = false;
  const int trials = 60;
  std::array<ParamVector, 2> sq_joint{ParamVector::Zero(), ParamVector::Zero()};
  std::array<ParamVector, 2> sq_seq{ParamVector::Zero(), ParamVector::Zero()};
  std::array<ParamMatrix, 2> bound;
  ParamMatrix norm_bound;
  for (int t = 0; t < trials; ++t) {
    const auto sim =
        SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, so, testing::TestSeed(500) + t);
    const ReferenceFreeResult rj =
        FitReferenceFree(StaticFitOptions{}, joint, sim.data, Nominals(), noise);
    const ReferenceFreeResult rs =
        FitReferenceFree(StaticFitOptions{}, sequential, sim.data, Nominals(), noise);
    if (t == 0) {
      bound = {rj.bound.accel_joint_split, rj.bound.gyro_joint_split};
      norm_bound = rj.bound.accel;
      for (int i : AccelGaugeFree()) {
        // More data: never a looser bound.
        EXPECT_LE(bound[0](i, i), norm_bound(i, i) * (1 + 1e-9)) << ParamNames()[i];
      }
    }
    for (int s = 0; s < 2; ++s) {
      ASSERT_TRUE(rj.fit[s].converged) << rj.solver[s].BriefReport();
      for (int i = 0; i < kNumParams; ++i) {
        if (bound[s](i, i) <= 0) continue;
        EXPECT_NEAR(std::sqrt(rj.fit[s].covariance(i, i) / bound[s](i, i)), 1.0, 0.038)
            << SensorName(static_cast<Sensor>(s)) << " " << ParamNames()[i] << " trial " << t;
      }
      sq_joint[s] += (rj.fit[s].params - truth[s].ToVector()).cwiseAbs2();
      sq_seq[s] += (rs.fit[s].params - truth[s].ToVector()).cwiseAbs2();
    }
  }
  int free = 0;
  for (int s = 0; s < 2; ++s) free += (bound[s].diagonal().array() > 0).count();
  const double limit = testing::ChiSquareUpperQuantile(5e-5 / free, trials);
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      if (bound[s](i, i) <= 0) continue;
      EXPECT_LT(sq_joint[s][i] / bound[s](i, i), limit)
          << SensorName(static_cast<Sensor>(s)) << " " << ParamNames()[i];
      if (s == 0 && bound[0](i, i) < 0.5 * norm_bound(i, i)) {
        EXPECT_LT(sq_joint[s][i], sq_seq[s][i]) << ParamNames()[i];
      }
    }
  }
}

TEST(ReferenceFree, RefusesTooFewStaticPoses) {
  PosePlan plan = DefaultPosePlan(100);
  plan.poses.resize(8);
  const auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), OrientationsFromPlan(plan, 1),
                                         NoisyOptions(), 1);
  try {
    FitReferenceFree(StaticFitOptions{}, ReferenceFreeOptions{}, sim.data, Nominals(), {});
    FAIL() << "expected an observability error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kNumerical);
    EXPECT_NE(std::string(e.what()).find("8 training static poses"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("at least 9"), std::string::npos) << e.what();
  }
}

// Up vectors all in the platform y-z plane (turns about x only): the x axis
// of the accelerometer never sees gravity.
TEST(ReferenceFree, RefusesCoplanarUpVectorsNamingParameters) {
  std::vector<Eigen::Matrix3d> orient;
  for (int i = 0; i < 14; ++i) orient.push_back(ExpSO3(0.45 * i * Eigen::Vector3d::UnitX()));
  const auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, NoisyOptions(), 1);
  try {
    FitReferenceFree(StaticFitOptions{}, ReferenceFreeOptions{}, sim.data, Nominals(), {});
    FAIL() << "expected an observability error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("one plane"), std::string::npos) << what;
    EXPECT_NE(what.find("k_x"), std::string::npos) << what;
    EXPECT_NE(what.find("component along"), std::string::npos) << what;
  }
}

// Static poses in many orientations, but the recorded motions all turn
// about the platform x axis: the gyroscope's y/z scale is not determined.
TEST(ReferenceFree, RefusesMotionsAboutOneAxisNamingParameters) {
  auto orient = OrientationsFromPlan(DefaultPosePlan(100), 2);
  orient.resize(14);
  const int first_x = static_cast<int>(orient.size());
  for (int i = 1; i <= 10; ++i) {
    orient.push_back(orient.back() * ExpSO3(0.5 * (i % 2 ? 1 : -1.3) * Eigen::Vector3d::UnitX()));
  }
  auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, NoisyOptions(), 1);
  std::vector<MotionObservation> kept;
  for (auto& m : sim.data.motions) {
    if (m.from >= first_x - 1) kept.push_back(m);
  }
  sim.data.motions = kept;
  try {
    FitReferenceFree(StaticFitOptions{}, ReferenceFreeOptions{}, sim.data, Nominals(), {});
    FAIL() << "expected an observability error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("gyro"), std::string::npos) << what;
    EXPECT_NE(what.find("not determined"), std::string::npos) << what;
    EXPECT_NE(what.find("hardly turn about"), std::string::npos) << what;
    EXPECT_NE(e.hint().find("rotate about"), std::string::npos) << e.hint();
  }
}

// An accelerometer pose whose mean is off by 60 sigma of its norm (a bump
// during the hold): flagged; a Cauchy loss keeps the estimate within 4
// reported sigma of the truth, plain least squares does not.
TEST(ReferenceFree, RobustLossRejectsAnOutlierPose) {
  const auto orient = OrientationsFromPlan(DefaultPosePlan(100), 6);
  auto sim = SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, NoisyOptions(), 9);
  const double sigma_mean = NoisyOptions().accel_sigma[0] / std::sqrt(400.0);
  sim.data.statics[4].mean[0] += 60 * sigma_mean * sim.up[4].cwiseProduct(testing::ExampleAccel().k);
  const auto truth = GaugeTruth()[0].ToVector();
  StaticFitOptions o;
  const ReferenceFreeResult plain =
      FitReferenceFree(o, ReferenceFreeOptions{}, sim.data, Nominals(), {});
  o.robust.type = RobustLossOptions::Type::kCauchy;
  const ReferenceFreeResult robust =
      FitReferenceFree(o, ReferenceFreeOptions{}, sim.data, Nominals(), {});
  EXPECT_EQ(robust.fit[0].outliers, std::vector<int>{4});
  EXPECT_FALSE(plain.fit[0].outliers.empty());
  double worst_plain = 0, worst_robust = 0;
  for (int i : AccelGaugeFree()) {
    const double sd = std::sqrt(robust.fit[0].covariance(i, i));
    worst_plain = std::max(worst_plain, std::abs(plain.fit[0].params[i] - truth[i]) / sd);
    worst_robust = std::max(worst_robust, std::abs(robust.fit[0].params[i] - truth[i]) / sd);
  }
  EXPECT_LT(worst_robust, 4.0);
  EXPECT_GT(worst_plain, 4.0);
  EXPECT_LT(robust.fit[0].residuals[4].weight, 0.05);
}

// Monte-Carlo: the reported standard deviations of both sensors match the
// spread of the estimates. Per trial e_i / sd_i ~ N(0, 1) to within the
// reported variance's own error: the pooled sample variance over 27 x 399
// degrees of freedom has relative sd 1.4 %, so it is within 5 x 1.4 % = 7 %
// (6e-7 per axis to be exceeded); evaluating it at the estimate adds < 1e-3.
// Over 150 trials, per free parameter sum (e_i / sd_i)^2 ~ chi2_150 within
// that factor; bounds: its quantiles at 1e-4 / (2 x free parameters) each
// side, widened by 7 %. A variance about 1.8x too small or large fails half
// the time.
TEST(ReferenceFree, ReportedStdMatchesMonteCarloSpread) {
  const auto orient = OrientationsFromPlan(DefaultPosePlan(100), 7);
  const auto truth = GaugeTruth();
  const int trials = 150;
  std::array<ParamVector, 2> sum_z2{ParamVector::Zero(), ParamVector::Zero()};
  std::array<ParamVector, 2> reported{ParamVector::Zero(), ParamVector::Zero()};
  const uint64_t seed = testing::TestSeed(100);
  for (int t = 0; t < trials; ++t) {
    const auto sim =
        SimulateReferenceFree(testing::ExampleAccel(), TruthGyro(), orient, NoisyOptions(), seed + t);
    const ReferenceFreeResult r =
        FitReferenceFree(StaticFitOptions{}, ReferenceFreeOptions{}, sim.data, Nominals(), {});
    for (int s = 0; s < 2; ++s) {
      ASSERT_TRUE(r.fit[s].converged) << r.solver[s].BriefReport();
      const ParamVector e = r.fit[s].params - truth[s].ToVector();
      for (int i = 0; i < kNumParams; ++i) {
        const double v = r.fit[s].covariance(i, i);
        if (v > 0) sum_z2[s][i] += e[i] * e[i] / v;
        reported[s][i] += v;
      }
    }
  }
  int free = 0;
  for (int s = 0; s < 2; ++s) free += (reported[s].array() > 0).count();
  const double tail = 1e-4 / (2 * free), margin = 1.07;
  const double lo = testing::ChiSquareLowerQuantile(tail, trials) / margin;
  const double hi = testing::ChiSquareUpperQuantile(tail, trials) * margin;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      if (reported[s][i] == 0) continue;  // gauge
      EXPECT_GT(sum_z2[s][i], lo) << SensorName(static_cast<Sensor>(s)) << " " << ParamNames()[i];
      EXPECT_LT(sum_z2[s][i], hi) << SensorName(static_cast<Sensor>(s)) << " " << ParamNames()[i];
    }
  }
}

}  // namespace
}  // namespace chambercal
