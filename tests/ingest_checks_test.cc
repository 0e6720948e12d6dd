// Ingest's checks of the settled runs through the command line: a
// mislabelled pose and clipped rate poses are left out and named; clean
// sweeps lose nothing; the off-switches restore the runs.
//
// Sweeps come from `chambercal simulate` (ADXL345 + ITG-3200, the default
// 27-pose plan, 100 Hz, 4 s holds: about 350 samples a run).
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/artifacts.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

// simulate (with `sim` flags) and ingest (with `ingest` flags) in `tmp`.
PlateausArtifact SimulateAndIngest(const TempDir& tmp, const std::string& sim,
                                   const std::string& ingest, int seed) {
  const std::string d = tmp.path().string();
  const CommandResult s =
      RunChambercal("simulate --seed " + std::to_string(seed) +
                    " --settle-c-per-min 0.005 --noise-interval-s 20 " + sim + " -o " + d + "/sim");
  EXPECT_EQ(s.exit_code, 0) << s.err;
  const CommandResult i = RunChambercal("ingest " + d + "/sim/log.csv --plan " + d +
                                        "/sim/plan.csv " + ingest + " -o " + d + "/plateaus.json");
  EXPECT_EQ(i.exit_code, 0) << i.err;
  return ReadPlateaus(tmp.File("plateaus.json"));
}

// `e` is clipped on one axis of `sensor` ('a' or 'g') at +-value.
void ExpectClippedAt(const ExcludedPose& e, char sensor, double value) {
  EXPECT_EQ(e.reason, PoseExclusion::kClipped) << ExcludedPoseText(e);
  ASSERT_EQ(e.clipped.size(), 1u) << ExcludedPoseText(e);
  EXPECT_EQ(e.clipped[0].axis[0], sensor) << ExcludedPoseText(e);
  EXPECT_EQ(std::abs(e.clipped[0].value), value) << ExcludedPoseText(e);
}

int CountPose(const Plateau& p, int pose) {
  int n = 0;
  for (const PoseStats& st : p.poses) n += st.pose == pose;
  return n;
}

// Pose 5 (-z up, at rest) written as pose 8 (+y up, 100 deg/s) in the one
// plateau. Within the unit's spreads (CleanSweepsLoseNoPose: 1.50 m/s^2 per
// accelerometer axis, 0.16 rad/s per gyroscope axis at rest) its
// accelerometer mean is g (-z) where pose 8 has g (+y): >= 8.3 m/s^2 off on
// z, against pose 8's tolerance there of 3 (0.7845 + 0.34) + 1.745^2 x 0.1
// (lever arm) + 6 sigma (0.015) = 3.7 m/s^2, 4.6 m/s^2 beyond it (1900
// sigma of the mean): found whatever the noise. Best match: pose 5 scores
// at most 2 (1.5 / 3.38)^2 + (1.5 / 6.3)^2 + 3 (0.16 / 2.09)^2 = 0.47. The
// spin about -z (pose 11) is the only other pose with up -z; its wider
// accelerometer tolerance (+0.3 m/s^2) lowers that part by at most 16 %
// (0.07), while its gyroscope z reads >= 1.745 - 0.16 = 1.59 rad/s from
// -100 deg/s against 3 (0.06 x 1.745 + 0.698 + 0.035 x 1.745) = 2.59: +0.38.
// So pose 11 scores at least 0.38 - 0.07 - 0.02 = 0.29 more than pose 5
// (the same means enter both scores); every other pose has another up
// vector and scores at least 1.3 (the edge spins 23 and 25, each axis's
// difference less the unit's spread): pose 5 is named.
TEST(IngestChecks, MislabelledPoseIsLeftOutAndNamed) {
  TempDir tmp;
  const PlateausArtifact a = SimulateAndIngest(tmp, "--plateaus=25 --mislabel 0,5,8", "", 5);
  ASSERT_EQ(a.plateaus.size(), 1u);
  ASSERT_EQ(a.summary.excluded_poses.size(), 1u);
  const ExcludedPose& e = a.summary.excluded_poses[0];
  EXPECT_EQ(e.reason, PoseExclusion::kPoseLabel);
  EXPECT_EQ(e.plateau, 0);
  EXPECT_EQ(e.pose, 8);
  EXPECT_EQ(e.best_match, 5);
  EXPECT_EQ(a.summary.rejected.at("pose_label"), e.n_samples);
  // The hold of pose 8 the plan made stays; the mislabelled one is gone.
  EXPECT_EQ(CountPose(a.plateaus[0], 8), 1);
  for (const PoseStats& st : a.plateaus[0].poses) {
    if (st.pose == 8) {
      EXPECT_NE(st.t_start_s, e.t_start_s);
    }
  }
  EXPECT_GE(e.t_start_s, a.plateaus[0].t_start_s);
  EXPECT_LE(e.t_end_s, a.plateaus[0].t_end_s);

  // Switched off: the run is a pose of the plateau again, as before the check.
  TempDir off;
  const PlateausArtifact b =
      SimulateAndIngest(off, "--plateaus=25 --mislabel 0,5,8", "--no-pose-check", 5);
  EXPECT_TRUE(b.summary.excluded_poses.empty());
  EXPECT_EQ(b.summary.rejected.count("pose_label"), 0u);
  ASSERT_EQ(b.plateaus.size(), 1u);
  EXPECT_EQ(CountPose(b.plateaus[0], 8), 2);
  EXPECT_EQ(b.plateaus[0].poses.size(), a.plateaus[0].poses.size() + 1);
}

// Clean sweeps at -20, 25 and 60 degC: no run is left out, for any seed.
// Pose labels: within the simulated chip's spreads (datasets/unit_model.h,
// |dT| <= 45 degC from 25) an accelerometer axis reads its input within
// 1.54 % x g + 119 mg + 2 x 0.0092 rad x g = 1.50 m/s^2, the gyroscope
// within 3.9 % x 1.75 + 0.158 + 0.032 = 0.26 rad/s at 100 deg/s, against
// tolerances of at least 3 (0.7845 + 0.34) = 3.4 m/s^2 and 3 x 0.698 = 2.1
// rad/s: the 1.9 m/s^2 left is 780 sigma of a pose mean (0.042 m/s^2 /
// sqrt(300)), so a false flag has probability far below 1e-100.
// Clipping: per sample sigma >= 0.74 counts (accelerometer x, y), so no
// code holds more than 1 / (0.74 sqrt(2 pi)) = 0.54 of the samples; a run of
// n <= 400 sits at one for the 100 samples (1 s) of criterion (a) with
// probability <= 400 x 0.54^100 = 2e-24, and its variance (expectation >=
// 0.74^2 + 1/12 = 0.63) falls to 1/4 (criterion (b)) with probability <=
// (0.4 e^0.6)^((n-1)/2) = 3e-21 for n >= 300 (chi-square Chernoff bound).
// Over 81 runs x 6 axes x 2 sides the total is below 1e-17.
TEST(IngestChecks, CleanSweepsLoseNoPose) {
  for (int seed : {3, 11}) {
    TempDir tmp;
    const PlateausArtifact a = SimulateAndIngest(tmp, "--plateaus=-20,25,60", "", seed);
    ASSERT_EQ(a.plateaus.size(), 3u) << "seed " << seed;
    EXPECT_TRUE(a.summary.excluded_poses.empty())
        << "seed " << seed << ": " << ExcludedPosesText(a.summary.excluded_poses);
    EXPECT_EQ(a.summary.rejected.count("clipped"), 0u);
    EXPECT_EQ(a.summary.rejected.count("pose_label"), 0u);
    for (const Plateau& p : a.plateaus) EXPECT_EQ(p.poses.size(), 27u) << "seed " << seed;
  }
}

// Face spins at 2100 deg/s clip at +-28750 counts (inside the 16-bit
// register, so no row is saturated): 14.375 x 2100 x (1 - 0.02) - 5 x 14.375
// = 29500 counts > 28750 + 170 sigma (4.3 counts), so every sample of poses
// 6-11 reads the clip value, on their spin axis; the edge spins (1485 deg/s
// per axis, < 22000 counts) do not clip. The six face spins are left out,
// each named with its axis and value. The fit of the other 21 (all of them
// training poses: 3 x 21 - 12 = 51 dof) is the correct model: its gate
// passes with probability 1 - 1e-6 and k_z, determined by the four edge spins
// with a z component, lies within 5 reported sigma of the truth with
// probability 1 - 6e-7.
TEST(IngestChecks, ClippedPosesAreLeftOutAndTheFitIsConsistent) {
  TempDir tmp;
  const PlateausArtifact a =
      SimulateAndIngest(tmp, "--plateaus=25 --rate-table-dps 2100 --gyro-clip-counts 28750", "", 5);
  ASSERT_EQ(a.plateaus.size(), 1u);
  ASSERT_EQ(a.summary.excluded_poses.size(), 6u) << ExcludedPosesText(a.summary.excluded_poses);
  long long rows = 0;
  for (const ExcludedPose& e : a.summary.excluded_poses) {
    ExpectClippedAt(e, 'g', 28750);
    EXPECT_EQ(e.plateau, 0);
    EXPECT_TRUE(e.pose >= 6 && e.pose <= 11) << ExcludedPoseText(e);
    rows += e.n_samples;
  }
  EXPECT_EQ(a.summary.rejected.at("clipped"), rows);
  EXPECT_EQ(a.plateaus[0].poses.size(), 21u);

  const std::string d = tmp.path().string();
  const CommandResult fit = RunChambercal("fit " + d + "/plateaus.json -o " + d + "/fit.json");
  ASSERT_EQ(fit.exit_code, 0) << fit.err;
  const SensorFit& g = ReadFit(tmp.File("fit.json")).plateaus.at(0).sensor[1];
  EXPECT_EQ(g.status, "converged") << ConsistencyText(g);
  EXPECT_GE(g.p_value, 1e-6);
  const TruthArtifact truth = ReadTruth(tmp.File("sim/truth.json"));
  const double k_z = truth.plateaus.at(0).params[1][kKz];
  const double sigma = std::sqrt(g.covariance(kKz, kKz));
  EXPECT_LE(std::abs(g.params[kKz] - k_z), 5 * sigma)
      << "k_z " << g.params[kKz] << " truth " << k_z << " sigma " << sigma;

  // Switched off: the clipped runs are poses again.
  TempDir off;
  const PlateausArtifact b = SimulateAndIngest(
      off, "--plateaus=25 --rate-table-dps 2100 --gyro-clip-counts 28750", "--no-clip-detect", 5);
  EXPECT_TRUE(b.summary.excluded_poses.empty());
  ASSERT_EQ(b.plateaus.size(), 1u);
  EXPECT_EQ(b.plateaus[0].poses.size(), 27u);
}

// A log without a pose column (static intervals from the detector) with the
// accelerometer clipping at +-200 counts: a face reads 256 (1 - 0.0154) -
// 30.4 (119 mg) = 222 counts or more on its axis, 20 sigma (1.1 counts) above
// the clip, so every face interval and every rest at +z sits at +-200; a
// corner reads at most 148 (1.0154) + 30.4 + 2.4 (misalignment) = 183
// counts, 15 sigma below. The six face poses and the rests are left out;
// the eight corners stay, and the motion segments kept join consecutive
// kept intervals only.
TEST(IngestChecks, ClippedStaticIntervalsAreLeftOutWithTheirMotion) {
  TempDir tmp;
  const PlateausArtifact a =
      SimulateAndIngest(tmp, "--plateaus=25 --accel-clip-counts 200 --no-pose-column", "", 4);
  ASSERT_EQ(a.plateaus.size(), 1u);
  const Plateau& p = a.plateaus[0];
  EXPECT_EQ(p.poses.size(), 8u);
  for (const PoseStats& st : p.poses) EXPECT_TRUE(st.pose >= 12 && st.pose <= 19) << st.pose;
  int faces = 0;
  for (const ExcludedPose& e : a.summary.excluded_poses) {
    ExpectClippedAt(e, 'a', 200);
    faces += e.pose >= 0 && e.pose <= 5;
  }
  EXPECT_GE(faces, 6);
  EXPECT_FALSE(p.motion.empty());
  for (const MotionSegment& m : p.motion) {
    EXPECT_GE(m.from, 0);
    EXPECT_EQ(m.to, m.from + 1);
    EXPECT_LT(m.to, static_cast<int>(p.poses.size()));
  }
}

// The same clip with a pose column, at 25 degC (the sensor within 3 degC of
// it: k within 1.03 %, b within 44 mg = 11 counts): the faces (static and
// spinning, poses 0-11 and 26) read >= 256 x 0.99 - 11 - 2.4 = 240 counts,
// every sample at the clip, and the rests at +z too; edges and corners read
// at most 181 x 1.0103 + 11 + 2.4 = 196 counts, and a stretch of 100
// samples at 200 is then out of reach (3.5 sigma above their mean each).
// The 13 face runs are left out, and the clipped rests are not taken for
// the plateau's noise (their Allan deviation would be zero, a non-finite
// white-noise density that made ingest fail): the plateau has noise
// statistics from an unclipped run, or none.
TEST(IngestChecks, ClippedRestsAreNotTheNoiseInterval) {
  TempDir tmp;
  const PlateausArtifact a = SimulateAndIngest(tmp, "--plateaus=25 --accel-clip-counts 200", "", 4);
  ASSERT_EQ(a.plateaus.size(), 1u);
  ASSERT_EQ(a.summary.excluded_poses.size(), 13u) << ExcludedPosesText(a.summary.excluded_poses);
  for (const ExcludedPose& e : a.summary.excluded_poses) {
    ExpectClippedAt(e, 'a', 200);
    EXPECT_TRUE(e.pose <= 11 || e.pose == 26) << ExcludedPoseText(e);
  }
  EXPECT_EQ(a.plateaus[0].poses.size(), 14u);
  if (a.plateaus[0].noise) {
    for (double v : a.plateaus[0].noise->sensor[0].white_noise_density) EXPECT_GT(v, 0);
  }
}

}  // namespace
}  // namespace chambercal
