// Reference-free calibration of the real Xsens log of imu_tk
// (shared/datasets/imu_tk_xsens): ingest's imu_tk reader and static-interval
// detector, then the fit stage in reference-free mode with the xsens_mti
// profile. Skipped when the shared datasets are not present.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "core/artifacts.h"
#include "core/profile.h"
#include "fit/fit_stage.h"
#include "ingest/ingest.h"

namespace chambercal {
namespace {

const std::string kDataDir = std::string(CHAMBERCAL_SHARED_DIR) + "/datasets/imu_tk_xsens";

// Factory calibration quoted in the dataset's README.
constexpr double kAccelK[3] = {415, 413, 415};        // counts per m/s^2
constexpr double kAccelB[3] = {33123, 33276, 32360};  // counts
constexpr double kGyroK[3] = {4778, 4758, 4766};      // counts per rad/s
constexpr double kGyroB[3] = {32768, 32466, 32485};   // counts

struct XsensFit {
  PlateausArtifact plateaus;
  FitArtifact fit;
  FitStageSummary summary;
};

XsensFit Calibrate() {
  XsensFit out;
  ingest::IngestOptions io;
  io.layout = ingest::Layout::kImuTk;
  io.profile = "xsens_mti";
  io.profiles_dir = std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/profiles";
  io.gravity_mps2 = 9.81744;  // the value the imu_tk authors used (README)
  ingest::IngestStageSummary is;
  out.plateaus =
      ingest::Ingest(io, {kDataDir + "/xsens_acc.mat", kDataDir + "/xsens_gyro.mat"}, "", &is);
  FitStageOptions fo;
  fo.mode = FitStageOptions::Mode::kReferenceFree;
  fo.split = FitStageOptions::Split::kAll;
  const SensorProfile profile = LoadProfile("xsens_mti", io.profiles_dir);
  SetFromProfile(profile, {0, 0}, out.plateaus.summary.rate_hz, 5, &fo);
  out.fit = FitPlateaus(fo, out.plateaus, &out.summary);
  return out;
}

// Acceptance: the sensitivities within 0.5 % and the offsets within 0.3 % of
// the factory values. The README expects a reference-free calibration of this
// log to land within a few tenths of a percent / tens of counts of them; the
// factory values are a data-sheet calibration of the same unit, not a ground
// truth, so the bound is that agreement, not the estimate's own (much smaller)
// standard deviation.
TEST(XsensReferenceFree, MatchesFactoryCalibration) {
  if (!std::filesystem::exists(kDataDir + "/xsens_acc.mat")) {
    GTEST_SKIP() << "no shared dataset at " << kDataDir;
  }
  const XsensFit x = Calibrate();
  ASSERT_EQ(x.plateaus.plateaus.size(), 1u);
  EXPECT_GE(x.plateaus.plateaus[0].poses.size(), 30u);  // about 40 static poses in the log
  ASSERT_EQ(x.fit.plateaus.size(), 1u);
  const SensorFit& accel = x.fit.plateaus[0].sensor[0];
  const SensorFit& gyro = x.fit.plateaus[0].sensor[1];
  ASSERT_TRUE(accel.converged) << accel.status;
  ASSERT_TRUE(gyro.converged) << gyro.status;
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(accel.params[kKx + i] / kAccelK[i], 1.0, 0.005) << "accel k " << i;
    EXPECT_NEAR(accel.params[kBx + i] / kAccelB[i], 1.0, 0.003) << "accel b " << i;
    EXPECT_NEAR(gyro.params[kKx + i] / kGyroK[i], 1.0, 0.005) << "gyro k " << i;
    EXPECT_NEAR(gyro.params[kBx + i] / kGyroB[i], 1.0, 0.003) << "gyro b " << i;
  }
  // The gravity norm before calibration (the profile's nominal 415 counts per
  // m/s^2 and zero code 32768 on every axis) is off by tens of mg because of
  // the ~400-count offsets; after calibration the residual is at the level of
  // the unit's nonlinearity and the rest of the static poses, well below 1 mg.
  EXPECT_GT(accel.rms_raw_train, 20.0);  // mg
  EXPECT_LT(accel.rms_train, 1.0);       // mg
  EXPECT_EQ(accel.residual_unit, "mg");
  EXPECT_FALSE(accel.gauge.empty());
  // The gravity direction after each motion matches the integrated gyroscope
  // to about a degree (hand-held turns of 90-180 deg); before calibration the
  // 1-2 % scale errors and 3-degree misalignments leave several degrees.
  EXPECT_LT(gyro.rms_train, 1.0);  // deg
  EXPECT_GT(gyro.rms_raw_train, 2 * gyro.rms_train);
  RecordProperty("accel_norm_rms_before_mg", std::to_string(accel.rms_raw_train));
  RecordProperty("accel_norm_rms_after_mg", std::to_string(accel.rms_train));
}

}  // namespace
}  // namespace chambercal
