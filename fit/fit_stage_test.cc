#include "fit/fit_stage.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/error.h"
#include "core/pose_plan.h"
#include "fit/testing/synthetic.h"
#include "tests/stat_util.h"

namespace chambercal {
namespace {

SensorParams Accel() { return testing::ExampleAccel(); }
SensorParams Gyro() {
  SensorParams p;
  p.k = Eigen::Vector3d(830.1, 815.7, 826.4);
  p.b = Eigen::Vector3d(-40.0, 25.0, 61.0);
  p.alpha << -0.003, 0.007, 0.002, -0.004, 0.006, 0.001;
  return p;
}

testing::SyntheticOptions Noisy() {
  testing::SyntheticOptions o;
  o.accel_sigma = Eigen::Vector3d::Constant(0.74);
  o.gyro_sigma = Eigen::Vector3d::Constant(4.3);
  return o;
}

TEST(FitStage, NoiseSampleCovarianceAddsQuantisation) {
  const Eigen::Matrix3d c = NoiseSampleCovariance(Eigen::Vector3d::Constant(0.01),
                                                  Eigen::Vector3d::Constant(20), 100, 1.0);
  EXPECT_NEAR(c(0, 0), 4.0 + 1.0 / 12, 1e-12);
  EXPECT_EQ(c(0, 1), 0);
}

// The stage in reference-free mode on a plateaus artifact: statics from the
// poses (ids = indices, no plan), motions from the motion segments, the even/
// odd split, fit.json round trip byte-identical with the appended fields.
TEST(FitStage, ReferenceFreeModeOnPlateausArtifact) {
  const PlateausArtifact in = testing::SimulateReferenceFreePlateaus(
      Accel(), Gyro(), testing::OrientationsFromPlan(DefaultPosePlan(100), 2), Noisy(), 4);
  FitStageOptions o;
  o.mode = FitStageOptions::Mode::kReferenceFree;
  o.split = FitStageOptions::Split::kEvenOdd;
  FitStageSummary sum;
  const FitArtifact fit = FitPlateaus(o, in, &sum);
  EXPECT_EQ(fit.mode, "reference_free");
  EXPECT_EQ(sum.fits, 2);
  EXPECT_EQ(sum.not_converged, 0);
  const SensorFit& a = fit.plateaus[0].sensor[0];
  const SensorFit& g = fit.plateaus[0].sensor[1];
  EXPECT_EQ(a.fixed_params, (std::vector<std::string>{"alpha_xy", "alpha_xz", "alpha_yx"}));
  EXPECT_EQ(a.residual_unit, "mg");
  EXPECT_EQ(g.residual_unit, "deg");
  // 14 training / 13 test statics; 13 / 13 motions (a motion follows the
  // static it ends at).
  int train = 0, test = 0;
  for (const PoseResidual& r : a.residuals) (r.train ? train : test)++;
  EXPECT_EQ(train, 14);
  EXPECT_EQ(test, 13);
  EXPECT_EQ(a.dof, 14 - 9);
  EXPECT_GT(a.rms_test, 0);
  EXPECT_GT(g.rms_test, 0);
  // Test residuals stay at the noise level: rho of an unbiased prediction is
  // ~1; 6 would be a 6-sigma miss.
  for (const SensorFit* f : {&a, &g}) {
    for (const PoseResidual& r : f->residuals) EXPECT_LT(r.rho, 6.0) << r.pose << " " << r.kind;
  }
  const std::string text = FormatFit(fit);
  EXPECT_EQ(FormatFit(ParseFit(text, "fit.json")), text);
  EXPECT_NE(text.find("\"gauge\""), std::string::npos);
}

TEST(FitStage, ReferenceFreeModeNeedsMotionSegments) {
  PlateausArtifact in = testing::SimulateReferenceFreePlateaus(
      Accel(), Gyro(), testing::OrientationsFromPlan(DefaultPosePlan(100), 2), Noisy(), 4);
  in.plateaus[0].motion.clear();
  FitStageOptions o;
  o.mode = FitStageOptions::Mode::kReferenceFree;
  try {
    FitPlateaus(o, in, nullptr);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find("no motion segments"), std::string::npos) << e.what();
  }
}

TEST(FitStage, KnownModeRefusesPosesWithoutPlanIds) {
  const PlateausArtifact in = testing::SimulateReferenceFreePlateaus(
      Accel(), Gyro(), testing::OrientationsFromPlan(DefaultPosePlan(100), 2), Noisy(), 4);
  try {
    FitPlateaus(FitStageOptions{}, in, nullptr);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(e.hint().find("reference-free"), std::string::npos) << e.hint();
  }
}

TEST(FitStage, SetFromProfileUsesNominalsNoiseAndOffsets) {
  SensorProfile p;
  p.sensor[0].sensitivity = Eigen::Vector3d::Constant(415);
  p.sensor[0].zero_counts = Eigen::Vector3d::Constant(32768);
  p.sensor[0].noise_density_si = 0.002;
  p.sensor[0].zero_offset_si = 2.0;
  p.sensor[1].sensitivity = Eigen::Vector3d::Constant(4778);
  p.sensor[1].noise_density_si = 0.001;
  p.sensor[1].zero_offset_si = 0.1;
  FitStageOptions o;
  SetFromProfile(p, {0, 1.0}, 100, 5, &o);
  EXPECT_EQ(o.nominal[0]->k[0], 415);
  EXPECT_EQ(o.nominal[0]->b[2], 32768);
  EXPECT_EQ(o.nominal[1]->k[1], 1.0);  // SI gyroscope log: k = 1, b = 0
  EXPECT_EQ(o.nominal[1]->b[1], 0.0);
  // sigma = 0.002 * 415 * 10 counts, plus rounding.
  EXPECT_NEAR((*o.noise_sample_cov[0])(0, 0), std::pow(8.3, 2) + 1.0 / 12, 1e-9);
  EXPECT_NEAR((*o.noise_sample_cov[1])(0, 0), std::pow(0.01, 2), 1e-15);
  EXPECT_EQ(o.bias_bound_si[0], 10.0);
  EXPECT_EQ(o.bias_bound_si[1], 0.5);
  // Counts: the floor follows the unit (one count); the SI gyroscope log
  // resolves one LSB of the part, 1/4778 rad/s.
  EXPECT_EQ(o.variance_floor[0], -1);
  EXPECT_NEAR(o.variance_floor[1], std::pow(1.0 / 4778, 2) / 12, 1e-20);
}

// A known-orientation plateau of the 27-pose plan with both sensors, in
// `units` (the same numbers whatever the unit: only the labels differ).
PlateausArtifact KnownPlateau(const std::array<std::string, 2>& units,
                              const PosePlan& plan = DefaultPosePlan(100)) {
  std::mt19937_64 rng(testing::TestSeed(5));
  // Accelerometer noise 0.2 count: its variance is below one count's 1/12.
  const auto a = testing::ObservePoses(Accel(), plan, 0.2, 400, rng);
  PlateausArtifact in;
  in.plan = plan;
  in.units = units;
  in.gravity_mps2 = 9.80665;
  Plateau p;
  for (const PoseObservation& o : a) {
    PoseStats ps;
    ps.pose = o.pose;
    ps.n_samples = o.n_samples;
    const Pose& pose = plan.poses[plan.Find(o.pose)];
    ps.mean = {o.mean, Gyro().Predict(TrueInput(Sensor::kGyro, pose, in.gravity_mps2))};
    ps.cov = {o.sample_cov, Eigen::Matrix3d::Identity() * 18.5};
    p.poses.push_back(ps);
  }
  in.plateaus.push_back(p);
  return in;
}

// The default fit delivers the calibration of every pose and reports its
// cross-validated error; the noise floor of a log in SI units is not one
// count of (m/s^2)^2.
TEST(FitStage, DefaultTrainsEveryPoseAndCrossValidates) {
  const PlateausArtifact in = KnownPlateau({"counts", "counts"});
  const FitArtifact fit = FitPlateaus(FitStageOptions{}, in, nullptr);
  const SensorFit& a = fit.plateaus[0].sensor[0];
  for (const PoseResidual& r : a.residuals) EXPECT_TRUE(r.train) << r.pose;
  // The plan's 12 spins turn about 12 axes: the lever arm is estimated.
  EXPECT_EQ(a.lever_arm.use, LeverArmUse::kEstimated);
  EXPECT_EQ(a.dof, 3 * 27 - 15);
  EXPECT_GT(a.rms_cv_si, a.rms_train_si);  // a pose left out is predicted worse
  EXPECT_GT(a.rms_cv_expected_si, 0);
  const std::string text = FormatFit(fit);
  EXPECT_NE(text.find("\"rms_cv_si\""), std::string::npos);
  EXPECT_NE(text.find("\"lever_arm\""), std::string::npos);
  EXPECT_EQ(FormatFit(ParseFit(text, "fit.json")), text);

  // The same numbers labelled m/s^2: without a profile the resolution is
  // unknown, so no floor, and the covariance is that of the sample noise.
  const FitArtifact si = FitPlateaus(FitStageOptions{}, KnownPlateau({"m/s^2", "rad/s"}), nullptr);
  FitStageOptions no_floor;
  no_floor.variance_floor = {0, 0};
  const FitArtifact exact = FitPlateaus(no_floor, in, nullptr);
  EXPECT_EQ(si.plateaus[0].sensor[0].covariance, exact.plateaus[0].sensor[0].covariance);
  EXPECT_NE(a.covariance, exact.plateaus[0].sensor[0].covariance);  // counts: 1/12 binds
}

// A plan without spins determines the accelerometer but not the gyroscope
// (every rate is zero): the accelerometer is still fitted and written, the
// gyroscope marked not_determined with the reason. Without any determined
// sensor the stage fails.
TEST(FitStage, OneSensorNotDeterminedKeepsTheOther) {
  PosePlan statics;
  for (const Pose& p : DefaultPosePlan(100).poses) {
    if (p.IsStatic()) statics.poses.push_back(p);
  }
  FitStageSummary sum;
  const FitArtifact fit = FitPlateaus(FitStageOptions{}, KnownPlateau({"counts", "counts"}, statics), &sum);
  const SensorFit& accel = fit.plateaus[0].sensor[0];
  const SensorFit& gyro = fit.plateaus[0].sensor[1];
  EXPECT_TRUE(accel.converged);
  EXPECT_EQ(gyro.status, kStatusNotDetermined);
  EXPECT_FALSE(gyro.converged);
  EXPECT_NE(gyro.reason.find("k_x, k_y, k_z"), std::string::npos) << gyro.reason;
  EXPECT_EQ(sum.not_determined, 1);
  EXPECT_NE(sum.BriefReport().find("1 not determined"), std::string::npos) << sum.BriefReport();
  const std::string text = FormatFit(fit);
  EXPECT_EQ(FormatFit(ParseFit(text, "fit.json")), text);

  PosePlan flat;  // three coplanar faces: neither sensor is determined
  for (const Pose& p : statics.poses) {
    if (p.up.z() == 0 && flat.poses.size() < 4) flat.poses.push_back(p);
  }
  EXPECT_THROW(FitPlateaus(FitStageOptions{}, KnownPlateau({"counts", "counts"}, flat), nullptr),
               Error);
}

}  // namespace
}  // namespace chambercal
