#include "ingest/ingest.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>

#include "core/atomic_file.h"
#include "core/gravity.h"
#include "core/profile.h"
#include "core/text_util.h"
#include "ingest/test_util.h"
#include "tests/stat_util.h"

namespace chambercal::ingest {
namespace {

using testing::ExpectError;
using testing::MakeSweep;
using testing::SweepOptions;
using testing::SweepTruth;
using testing::TempDir;
using testing::WriteGzip;
using testing::WriteText;

std::string ProfilesDir() { return std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/profiles"; }

IngestOptions Defaults() {
  IngestOptions o;
  o.profiles_dir = ProfilesDir();
  return o;
}

std::string PlanFile(const TempDir& dir) {
  const std::string path = dir.File("plan.csv");
  WriteText(path, FormatPosePlan(DefaultPosePlan(30)));
  return path;
}

// The shortest noise interval [s] the soak (labelled -1) before a plateau's
// poses gives in a MakeSweep log: the soak and the move before the first
// pose, less 7 detector windows (w = 1 s). The rest ends one or two windows
// before the pose (the rollback before motion) and starts at most 5 windows
// into the soak: in the first soak the noise floor needs 4 windows of values
// after the first full window; after a ramp (5 deg C/min) the rest holds up
// to 4 windows of its tail (a window in a ramp lies 0.083 deg C k / 2 from
// the mean of the k - 1 before, more than edge_tolerance_c / 2 = 0.125 from
// k = 4 on, 12 sigma) and may restart until the soak outweighs the tail,
// 3.3 s into the soak (later, a window mean would have to stray 9 sigma
// with 0.02 deg C noise: < 1e-18 per window). Shorter only when a window of
// the soak looks like motion, its variance norm above 4 x the 10 % quantile
// (an axis's chi^2_49 > 167, 7.5 sigma: < 1e-13 per window and axis): the
// false-failure probability is below 1e-7 for the ~1e5 windows of a sweep.
double SoakNoiseLowerBound(const SweepOptions& so) {
  return so.soak_s + so.move_s - 7 * IngestOptions().detector.window_s;
}

// The artifact without the file list (which names the inputs).
std::string Canonical(PlateausArtifact a) {
  a.summary.files.clear();
  return FormatPlateaus(a);
}

// z of the white-noise density checks: two-sided 5e-5 / 9 (3 plateaus x 3
// axes).
const double kDensityZ = 4.54;

// The pose statistics against the sweep's noise: 3 plateaus x 10 poses x 3
// axes x (accel mean, gyro mean, accel variance) = 270 checks, each allowed a
// false-failure probability of 1.9e-7 (5e-5 in all; the density checks take
// the other 5e-5): the means N(truth, sigma^2 / n) within z = 5.21 sd (+ 0.5
// count for the rounding of the true value), the sample variance
// (n - 1) s^2 / var ~ chi2_(n - 1) within its quantiles (the samples are
// normal plus the near-uniform rounding of variance 1/12, whose negative
// excess kurtosis only narrows the spread).
TEST(Ingest, KnownPosesOnASyntheticSweep) {
  TempDir dir;
  SweepOptions so;
  so.seed = static_cast<unsigned>(chambercal::testing::TestSeed(so.seed));
  so.plateaus_c = {20, 40, 0};
  so.poses = {0, 1, 2, 3, 4, 5, 6, 9, 12, 26};
  SweepTruth truth;
  WriteText(dir.File("sweep.csv"), MakeSweep(so, &truth));
  IngestStageSummary summary;
  const PlateausArtifact a = Ingest(Defaults(), {dir.File("sweep.csv")}, PlanFile(dir), &summary);
  EXPECT_EQ(a.unit_id, "synth-1");
  EXPECT_EQ(a.sensor_profile, "mpu6050");
  EXPECT_EQ(a.metadata.at("rate_hz"), "50");
  EXPECT_EQ(a.units[0], "counts");
  EXPECT_EQ(a.gravity_mps2, kStandardGravity);
  ASSERT_EQ(a.plateaus.size(), 3u);
  const std::vector<PlateauDirection> dirs = {PlateauDirection::kFirst, PlateauDirection::kHeating,
                                              PlateauDirection::kCooling};
  const PosePlan plan = DefaultPosePlan(30);
  const double n = so.hold_s * so.rate_hz;
  const double tail = 5e-5 / 270 / 2;
  const double kZ = chambercal::testing::NormalUpperQuantile(tail);
  const double var_lo = chambercal::testing::ChiSquareLowerQuantile(tail, n - 1) / (n - 1);
  const double var_hi = chambercal::testing::ChiSquareUpperQuantile(tail, n - 1) / (n - 1);
  size_t k = 0;
  for (size_t p = 0; p < 3; ++p) {
    const Plateau& pl = a.plateaus[p];
    EXPECT_EQ(pl.direction, dirs[p]);
    // temp_c noise 0.02 deg C, quantised to 0.01: the mean of 200 samples is
    // within 0.01 deg C (5 sigma).
    EXPECT_NEAR(pl.temp_c, so.plateaus_c[p], 0.01);
    ASSERT_EQ(pl.poses.size(), so.poses.size());
    for (const PoseStats& s : pl.poses) {
      const auto& run = truth.runs[k++];
      EXPECT_EQ(s.pose, run.pose);
      EXPECT_EQ(s.n_samples, run.n);
      EXPECT_NEAR(s.t_start_s, run.t_start, 1e-9);
      const Pose& pose = plan.poses[static_cast<size_t>(s.pose)];
      for (int i = 0; i < 3; ++i) {
        // Mean of n samples of sigma counts: 5 sigma / sqrt(n) (+ 0.5 for
        // the rounding of the true value to counts).
        const double a_true = pose.up[i] * so.gravity * so.accel_counts_per_mps2;
        const double g_true = pose.rate_dps[i] * M_PI / 180 * so.gyro_counts_per_rads;
        EXPECT_NEAR(s.mean[0][i], a_true, kZ * so.accel_noise / std::sqrt(n) + 0.5);
        EXPECT_NEAR(s.mean[1][i], g_true, kZ * so.gyro_noise / std::sqrt(n) + 0.5);
        const double va = so.accel_noise * so.accel_noise + 1.0 / 12;
        EXPECT_GT(s.cov[0](i, i), va * var_lo) << "pose " << s.pose << " axis " << i;
        EXPECT_LT(s.cov[0](i, i), va * var_hi) << "pose " << s.pose << " axis " << i;
      }
    }
    // Noise from the 150 s soak (labelled -1), the longest static interval.
    ASSERT_TRUE(pl.noise.has_value());
    EXPECT_GT(pl.noise->t_end_s - pl.noise->t_start_s, SoakNoiseLowerBound(so)) << p;
    EXPECT_LT(pl.noise->t_end_s, pl.poses.front().t_start_s);
    // Density sigma_total / sqrt(rate). The overlapping ADEV at tau = 1 s
    // from K clusters has relative sd sqrt(1 / (3 K)) for white noise, below
    // 1 / sqrt(2 (K - 1)); assuming the density (a fit weighted to short
    // taus) is no noisier, 4.54 of those is exceeded with probability
    // 5.6e-6 per axis (normal tail), 5e-5 over 3 plateaus x 3 axes.
    const double k1 = pl.noise->t_end_s - pl.noise->t_start_s;
    const double tol = kDensityZ / std::sqrt(2 * (k1 - 1));
    const double density =
        std::sqrt(so.accel_noise * so.accel_noise + 1.0 / 12) / std::sqrt(so.rate_hz);
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(pl.noise->sensor[0].white_noise_density[i] / density, 1.0, tol) << p << " " << i;
    }
  }
  // Every row is used or rejected for a reason.
  EXPECT_EQ(a.summary.rows_read, truth.rows);
  EXPECT_EQ(a.summary.rows_used, static_cast<long long>(3 * so.poses.size() * n));
  EXPECT_EQ(a.summary.rejected.at("moving"), truth.rows - a.summary.rows_used);
  EXPECT_NEAR(a.summary.rate_hz, 50, 1e-9);
  EXPECT_LE(a.trace_t_s.size(), 2000u);
  EXPECT_EQ(a.trace_chamber_c.size(), a.trace_t_s.size());
  ASSERT_FALSE(a.summary.notes.empty());
  EXPECT_NE(a.summary.notes[0].find("standard gravity"), std::string::npos);
  EXPECT_EQ(summary.plateaus, 3);
  EXPECT_NE(summary.BriefReport().find("3 plateaus"), std::string::npos) << summary.BriefReport();
  // The soaks are rows labelled moving that the noise statistics use: the
  // summary counts them (one row per sample of each plateau's interval).
  EXPECT_EQ(summary.noise_plateaus, 3);
  long long noise_rows = 0;
  for (const Plateau& pl : a.plateaus) {
    noise_rows += std::llround((pl.noise->t_end_s - pl.noise->t_start_s) * so.rate_hz) + 1;
  }
  EXPECT_EQ(summary.noise_rows, noise_rows);
  EXPECT_EQ(summary.noise_rows_labelled_moving, noise_rows);
  EXPECT_LT(noise_rows, a.summary.rejected.at("moving"));
  EXPECT_NE(summary.BriefReport().find("static, used for the noise statistics"), std::string::npos)
      << summary.BriefReport();
  // Round trip of the artifact with the appended fields.
  const std::string text = FormatPlateaus(a);
  EXPECT_EQ(FormatPlateaus(ParsePlateaus(text, "p.json")), text);
}

// A static interval longer than allan_max_points enters whole, averaged in
// blocks: the same interval and white-noise density as with room for every
// sample, the curve starting at tau = block / rate.
TEST(Ingest, LongRestIsAveragedIntoBoundedAllanBuffer) {
  TempDir dir;
  SweepOptions so;
  so.seed = static_cast<unsigned>(chambercal::testing::TestSeed(so.seed));
  so.plateaus_c = {20};
  so.poses = {0, 1, 2, 3, 4, 5};
  WriteText(dir.File("sweep.csv"), MakeSweep(so, nullptr));
  IngestStageSummary summary;
  const PlateausArtifact full =
      Ingest(Defaults(), {dir.File("sweep.csv")}, PlanFile(dir), &summary);
  IngestOptions o = Defaults();
  o.allan_max_points = 300;  // rounded down to 256 points
  const PlateausArtifact small = Ingest(o, {dir.File("sweep.csv")}, PlanFile(dir), &summary);
  ASSERT_EQ(full.plateaus.size(), 1u);
  ASSERT_EQ(small.plateaus.size(), 1u);
  ASSERT_TRUE(full.plateaus[0].noise.has_value());
  ASSERT_TRUE(small.plateaus[0].noise.has_value());
  const NoiseStats& a = *full.plateaus[0].noise;
  const NoiseStats& b = *small.plateaus[0].noise;
  // The soak: 150 s at 50 Hz = 7500 samples (MakeSweep), more than 256.
  const double span = a.t_end_s - a.t_start_s;
  ASSERT_GT(span * so.rate_hz, 256);
  size_t block = 1;
  while ((span * so.rate_hz + 1) / static_cast<double>(block) > 256) block *= 2;
  EXPECT_EQ(b.t_start_s, a.t_start_s);
  // Whole blocks only: at most one block short of the full interval.
  EXPECT_LE(a.t_end_s - b.t_end_s, static_cast<double>(block) / so.rate_hz + 1e-9);
  ASSERT_FALSE(b.sensor[0].tau_s.empty());
  EXPECT_NEAR(b.sensor[0].tau_s.front(), static_cast<double>(block) / so.rate_hz, 1e-6);
  EXPECT_LT(b.sensor[0].tau_s.size(), a.sensor[0].tau_s.size());
  // Density: the tolerance of KnownPosesOnASyntheticSweep (tau = 1 s
  // clusters), applied to both.
  const double tol = kDensityZ / std::sqrt(2 * (span - 1));
  const double density =
      std::sqrt(so.accel_noise * so.accel_noise + 1.0 / 12) / std::sqrt(so.rate_hz);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(a.sensor[0].white_noise_density[i] / density, 1.0, tol) << i;
    EXPECT_NEAR(b.sensor[0].white_noise_density[i] / density, 1.0, tol) << i;
  }
}

// A noisy temperature reading (0.06 deg C, 3 x the sweep's) does not cut
// the soak: the rest compares window means (0.0085 deg C) with the rest's
// mean, restarting at 0.125 deg C, 10 sigma or more; a row against the
// rest's first row (0.085 deg C) would pass 0.25 deg C every few hundred
// rows.
TEST(Ingest, NoisyTemperatureDoesNotCutTheSoak) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {20};
  so.temp_noise_c = 0.06;
  so.seed = static_cast<unsigned>(chambercal::testing::TestSeed(so.seed));
  WriteText(dir.File("sweep.csv"), MakeSweep(so));
  IngestStageSummary summary;
  const PlateausArtifact a = Ingest(Defaults(), {dir.File("sweep.csv")}, PlanFile(dir), &summary);
  ASSERT_EQ(a.plateaus.size(), 1u);
  const Plateau& pl = a.plateaus[0];
  ASSERT_TRUE(pl.noise.has_value());
  EXPECT_GT(pl.noise->t_end_s - pl.noise->t_start_s, SoakNoiseLowerBound(so));
  EXPECT_LT(pl.noise->t_end_s, pl.poses.front().t_start_s);
}

// A run's Allan buffer is reused by the next run: nothing of the run before
// may enter it. Runs of 30 s at 50 Hz with at most 128 points per axis are
// averaged into points of 16 samples, and each ends inside a point. The
// noise of the second plateau (its first static run, all runs being equally
// long) is then the same whether the log starts with the first plateau or
// in the ramp between the two.
TEST(Ingest, AllanBufferStartsEmptyForEachRun) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {20, 40};
  so.hold_s = 30;
  SweepTruth truth;
  const std::string text = MakeSweep(so, &truth);
  ASSERT_EQ(truth.plateau_spans.size(), 2u);
  const double t_cut = 0.5 * (truth.plateau_spans[0].second + truth.plateau_spans[1].first);
  // The header, then the rows from t_cut on.
  std::string cut;
  size_t pos = 0;
  bool rows = false;
  while (pos < text.size()) {
    const size_t end = text.find('\n', pos);
    const std::string line = text.substr(pos, end - pos + 1);
    pos = end + 1;
    if (!rows && line[0] != '#' && std::isdigit(static_cast<unsigned char>(line[0]))) rows = true;
    if (!rows || std::stod(line) >= t_cut) cut += line;
  }
  WriteText(dir.File("whole.csv"), text);
  WriteText(dir.File("cut.csv"), cut);
  IngestOptions o = Defaults();
  o.noise_from_rests = false;
  o.allan_max_points = 128;
  IngestStageSummary summary;
  const PlateausArtifact whole = Ingest(o, {dir.File("whole.csv")}, PlanFile(dir), &summary);
  const PlateausArtifact part = Ingest(o, {dir.File("cut.csv")}, PlanFile(dir), &summary);
  ASSERT_EQ(whole.plateaus.size(), 2u);
  ASSERT_EQ(part.plateaus.size(), 1u);
  ASSERT_TRUE(whole.plateaus[1].noise.has_value());
  ASSERT_TRUE(part.plateaus[0].noise.has_value());
  const NoiseStats& a = *whole.plateaus[1].noise;
  const NoiseStats& b = *part.plateaus[0].noise;
  EXPECT_EQ(a.t_start_s, b.t_start_s);
  EXPECT_EQ(a.t_end_s, b.t_end_s);
  for (int k = 0; k < 2; ++k) {
    ASSERT_GT(a.sensor[k].tau_s.size(), 1u);
    EXPECT_NEAR(a.sensor[k].tau_s.front(), 16 / so.rate_hz, 1e-9);  // points of 16 samples
    EXPECT_EQ(a.sensor[k].tau_s, b.sensor[k].tau_s);
    for (int i = 0; i < 3; ++i) EXPECT_EQ(a.sensor[k].adev[i], b.sensor[k].adev[i]) << k << i;
  }
}

// Threads, block size, gzip and splitting the sweep into one file per
// plateau do not change a byte of the artifact.
TEST(Ingest, ArtifactIndependentOfThreadsBlocksGzipAndSplitting) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25, 45};
  const std::string text = MakeSweep(so);
  WriteText(dir.File("all.csv"), text);
  WriteGzip(dir.File("all.csv.gz"), text);
  // Split during the ramp (rows labelled -1, far from any rest or pose).
  const size_t header_end = text.find("t,temp_c");
  const size_t data_start = text.find('\n', header_end) + 1;
  const std::string meta_header = text.substr(0, data_start);
  size_t cut = text.size() / 2;
  cut = text.find('\n', cut) + 1;
  WriteText(dir.File("part1.csv"), text.substr(0, cut));
  WriteText(dir.File("part2.csv"), meta_header + text.substr(cut));
  const std::string plan = PlanFile(dir);
  IngestOptions o = Defaults();
  o.threads = 1;
  const std::string ref = Canonical(Ingest(o, {dir.File("all.csv")}, plan, nullptr));
  for (int threads : {2, 3}) {
    for (size_t block : {size_t{8192}, size_t{1} << 20}) {
      IngestOptions t = Defaults();
      t.threads = threads;
      t.block_bytes = block;
      EXPECT_EQ(Canonical(Ingest(t, {dir.File("all.csv")}, plan, nullptr)), ref) << threads;
      EXPECT_EQ(Canonical(Ingest(t, {dir.File("all.csv.gz")}, plan, nullptr)), ref) << threads;
    }
  }
  EXPECT_EQ(Canonical(Ingest(o, {dir.File("part1.csv"), dir.File("part2.csv")}, plan, nullptr)),
            ref);
}

// Replaces field `col` (0-based) of the data rows [first, first + count).
std::string EditRows(const std::string& text, long long first, long long count, int col,
                     const std::string& value) {
  std::string out;
  size_t pos = text.find('\n', text.find("t,temp_c")) + 1;
  out = text.substr(0, pos);
  long long row = 0;
  while (pos < text.size()) {
    const size_t nl = text.find('\n', pos);
    std::string line = text.substr(pos, nl - pos);
    if (row >= first && row < first + count) {
      auto fields = SplitFields(line, ',');
      std::string edited;
      for (size_t i = 0; i < fields.size(); ++i) {
        edited += (i ? "," : "") + (static_cast<int>(i) == col ? value : std::string(fields[i]));
      }
      line = edited;
    }
    out += line + "\n";
    pos = nl + 1;
    ++row;
  }
  return out;
}

// An error late in a log (a bad field the parser rejects, a time step back
// the row checks reject) is the same error, at the same line and column,
// whether the rows are consumed on the calling thread or, with worker
// threads and small blocks, on the workers that parsed them.
TEST(Ingest, LateErrorsAreTheSameOnWorkerThreads) {
  TempDir dir;
  SweepOptions so;
  const std::string text = MakeSweep(so);
  const long long rows = static_cast<long long>(std::count(text.begin(), text.end(), '\n')) - 20;
  ASSERT_GT(rows, 20000);
  const long long late = rows - 5000;
  WriteText(dir.File("field.csv"), EditRows(text, late, 1, 3, "1.2.3"));
  WriteText(dir.File("time.csv"), EditRows(text, late, 1, 0, "0.5"));
  const std::string plan = PlanFile(dir);
  for (const char* file : {"field.csv", "time.csv"}) {
    IngestOptions o = Defaults();
    o.threads = 1;
    const std::string ref =
        ExpectError([&] { Ingest(o, {dir.File(file)}, plan, nullptr); }, ErrorKind::kInput, {file});
    EXPECT_EQ(ref.find("NO ERROR"), std::string::npos) << ref;
    EXPECT_EQ(ref.find("MISSING"), std::string::npos) << ref;
    for (size_t block : {size_t{4096}, size_t{65536}}) {
      IngestOptions t = Defaults();
      t.threads = 2;
      t.block_bytes = block;
      EXPECT_EQ(ExpectError([&] { Ingest(t, {dir.File(file)}, plan, nullptr); }, ErrorKind::kInput,
                            {file}),
                ref)
          << file << " " << block;
    }
  }
}

long long RowAt(const SweepTruth& truth, size_t run, double rate, double offset_s) {
  return static_cast<long long>(std::llround((truth.runs[run].t_start + offset_s) * rate));
}

TEST(Ingest, RejectedRowsAreCountedByReason) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  SweepTruth truth;
  std::string text = MakeSweep(so, &truth);
  // 7 saturated rows (MPU-6050 limit 32767) and 4 temperature glitches
  // inside pose runs, and one -300 deg C reading while moving.
  text = EditRows(text, RowAt(truth, 1, so.rate_hz, 1.0), 7, 2, "32767");
  text = EditRows(text, RowAt(truth, 2, so.rate_hz, 1.0), 4, 1, "60.00");
  text = EditRows(text, 100, 1, 1, "-300.0");
  WriteText(dir.File("a.csv"), text);
  const PlateausArtifact a = Ingest(Defaults(), {dir.File("a.csv")}, PlanFile(dir), nullptr);
  EXPECT_EQ(a.summary.rejected.at("saturated"), 7);
  // The glitch in a moving row is counted as moving (it is not used anyway).
  EXPECT_EQ(a.summary.rejected.at("temp_glitch"), 4);
  const long long expected_used =
      static_cast<long long>(so.poses.size() * so.hold_s * so.rate_hz) - 7 - 4;
  EXPECT_EQ(a.summary.rows_used, expected_used);
  long long total = a.summary.rows_used;
  for (const auto& [k, v] : a.summary.rejected) total += v;
  EXPECT_EQ(total, a.summary.rows_read);
  // The glitches did not reach the trace or the pose temperature.
  for (double temp : a.trace_temp_c) EXPECT_NEAR(temp, 25, 0.2);
  EXPECT_NEAR(a.plateaus[0].poses[2].temp_c, 25, 0.02);
}

// The text of a MakeSweep log with `line` inserted before data row `row`
// (0-based; the log's line of that row is row + 6).
std::string InsertLine(const std::string& text, long long row, const std::string& line) {
  size_t pos = text.find('\n', text.find("t,temp_c")) + 1;
  for (long long r = 0; r < row; ++r) pos = text.find('\n', pos) + 1;
  return text.substr(0, pos) + line + "\n" + text.substr(pos);
}

// The artifact without what bad lines add (summary.bad_rows, the listing,
// the marks of the pose runs, and the notes when asked).
std::string WithoutBadRows(PlateausArtifact a, bool notes = false) {
  a.summary.bad_rows.clear();
  a.summary.bad_rows_listed.clear();
  if (notes) a.summary.notes.clear();
  for (Plateau& p : a.plateaus) {
    for (PoseStats& st : p.poses) st.bad_rows = 0;
  }
  return Canonical(a);
}

// Two garbled lines, one inside pose run 2 and one while moving: fail (the
// default) stops at the first with file, line and column; skip gives the
// artifact of the log without them, bit for bit, plus their counts, their
// listing and the mark on run 2, whatever the threads, blocks and gzip;
// every data line is a row read or a bad line. More bad lines than
// max_bad_rows is an error naming the count and the first.
TEST(Ingest, SkippedBadLinesGiveTheArtifactOfTheLogWithoutThem) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  SweepTruth truth;
  const std::string clean = MakeSweep(so, &truth);
  WriteText(dir.File("clean.csv"), clean);
  const long long in_run = RowAt(truth, 2, so.rate_hz, 1.0);
  std::string text = InsertLine(clean, in_run, "12.5,25.0,1,2");  // too few fields
  text = InsertLine(text, 200, "4.02,25.0,1,2,3,4x,5,6,-1,25");   // not a number
  WriteText(dir.File("bad.csv"), text);
  WriteGzip(dir.File("bad.csv.gz"), text);
  const PlateausArtifact want = Ingest(Defaults(), {dir.File("clean.csv")}, PlanFile(dir), nullptr);

  std::string e = ExpectError(
      [&] { Ingest(Defaults(), {dir.File("bad.csv")}, PlanFile(dir), nullptr); }, ErrorKind::kInput,
      {dir.File("bad.csv") + ":206:17: input error: column 6 ('gx'): '4x'"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;

  IngestOptions o = Defaults();
  o.bad_rows = BadLines::kSkip;
  IngestStageSummary summary;
  const PlateausArtifact a = Ingest(o, {dir.File("bad.csv")}, PlanFile(dir), &summary);
  EXPECT_EQ(WithoutBadRows(a), Canonical(want));
  EXPECT_EQ(a.summary.bad_rows,
            (std::map<std::string, long long>{{"not_a_number", 1}, {"too_few_fields", 1}}));
  ASSERT_EQ(a.summary.bad_rows_listed.size(), 2u);
  const BadRow& first = a.summary.bad_rows_listed[0];
  EXPECT_EQ(first.file, dir.File("bad.csv"));
  EXPECT_EQ(first.line, 206);
  EXPECT_EQ(first.column, 17);
  EXPECT_EQ(first.reason, "not_a_number");
  const BadRow& second = a.summary.bad_rows_listed[1];
  EXPECT_EQ(second.line, in_run + 6 + 1);  // after the first inserted line
  EXPECT_EQ(second.column, 14);
  EXPECT_EQ(second.reason, "too_few_fields");
  for (const PoseStats& st : a.plateaus[0].poses) {
    EXPECT_EQ(st.bad_rows, st.pose == so.poses[2] ? 1 : 0) << st.pose;
  }
  const long long data_lines = truth.rows + 2;
  EXPECT_EQ(a.summary.rows_read + 2, data_lines);
  const std::string brief = summary.BriefReport();
  EXPECT_NE(brief.find("bad lines: 2 not read (not_a_number 1, too_few_fields 1; " +
                       dir.File("bad.csv") + ":206:17 not_a_number, " + dir.File("bad.csv") + ":" +
                       std::to_string(second.line) + ":14 too_few_fields)"),
            std::string::npos)
      << brief;
  // The same artifact from gzip, two threads and small blocks (the file
  // name aside).
  o.threads = 2;
  o.block_bytes = 4096;
  PlateausArtifact gz = Ingest(o, {dir.File("bad.csv.gz")}, PlanFile(dir), nullptr);
  for (BadRow& b : gz.summary.bad_rows_listed) b.file = dir.File("bad.csv");
  EXPECT_EQ(Canonical(gz), Canonical(a));

  o.max_bad_rows = 1;
  e = ExpectError([&] { Ingest(o, {dir.File("bad.csv")}, PlanFile(dir), nullptr); },
                  ErrorKind::kInput,
                  {dir.File("bad.csv") + ":206:17: input error: 2 bad lines by line " +
                       std::to_string(second.line) + " of " + dir.File("bad.csv") +
                       ", more than --max-bad-rows 1 allows; the first (here): column 6 ('gx')",
                   "raise --max-bad-rows"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
}

// Reference-free logs are read twice (detector, then runs): a skipped line
// is counted once, and marks the detected run it lies in.
TEST(Ingest, SkippedBadLineInAReferenceFreeLogIsCountedOnce) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  so.poses = {0, 1, 2, 3, 5, 12, 13, 19};
  so.soak_s = 30;
  so.dwell_s = 10;
  so.move_s = 2;
  so.pose_column = false;
  SweepTruth truth;
  const std::string clean = MakeSweep(so, &truth);
  WriteText(dir.File("clean.csv"), clean);
  // In the middle of the third pose's hold.
  const long long row = RowAt(truth, 2, so.rate_hz, so.hold_s / 2);
  WriteText(dir.File("bad.csv"), InsertLine(clean, row, "1,2,3,4,5,6,7,8,9,10,11"));
  IngestOptions o = Defaults();
  o.detector.window_s = 0.4;
  o.detector.min_duration_s = 0.5;
  const PlateausArtifact want = Ingest(o, {dir.File("clean.csv")}, PlanFile(dir), nullptr);
  o.bad_rows = BadLines::kSkip;
  const PlateausArtifact a = Ingest(o, {dir.File("bad.csv")}, PlanFile(dir), nullptr);
  EXPECT_EQ(WithoutBadRows(a), Canonical(want));
  EXPECT_EQ(a.summary.bad_rows, (std::map<std::string, long long>{{"too_many_fields", 1}}));
  ASSERT_EQ(a.summary.bad_rows_listed.size(), 1u);
  EXPECT_EQ(a.summary.bad_rows_listed[0].line, row + 6);
  long long marked = 0;
  for (const PoseStats& st : a.plateaus[0].poses) {
    marked += st.bad_rows;
    if (st.bad_rows > 0) {
      EXPECT_LT(st.t_start_s, truth.runs[2].t_start + so.hold_s / 2);
      EXPECT_GT(st.t_end_s, truth.runs[2].t_start + so.hold_s / 2);
    }
  }
  EXPECT_EQ(marked, 1);
}

// A last line cut short by the end of the file (what a killed logger
// leaves) is dropped and noted in both modes: the artifact is that of the
// log without it, plus the note and its count.
TEST(Ingest, CutLastLineIsDroppedWithANoteInBothModes) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  const std::string clean = MakeSweep(so);
  const size_t last = clean.rfind('\n', clean.size() - 2) + 1;
  WriteText(dir.File("clean.csv"), clean.substr(0, last));
  const std::string cut = clean.substr(0, last) + clean.substr(last, 12);
  WriteText(dir.File("cut.csv"), cut);
  const long long line = static_cast<long long>(std::count(cut.begin(), cut.end(), '\n')) + 1;
  const PlateausArtifact want = Ingest(Defaults(), {dir.File("clean.csv")}, PlanFile(dir), nullptr);
  for (const BadLines mode : {BadLines::kFail, BadLines::kSkip}) {
    IngestOptions o = Defaults();
    o.bad_rows = mode;
    IngestStageSummary summary;
    const PlateausArtifact a = Ingest(o, {dir.File("cut.csv")}, PlanFile(dir), &summary);
    EXPECT_EQ(WithoutBadRows(a, true), WithoutBadRows(want, true));
    EXPECT_EQ(a.summary.bad_rows, (std::map<std::string, long long>{{"cut_short_last_line", 1}}));
    ASSERT_EQ(a.summary.bad_rows_listed.size(), 1u);
    EXPECT_EQ(a.summary.bad_rows_listed[0].line, line);
    ASSERT_EQ(summary.warnings.size(), 1u);
    EXPECT_NE(summary.warnings[0].find("last line " + std::to_string(line) + " of " +
                                       dir.File("cut.csv") + " is cut short"),
              std::string::npos)
        << summary.warnings[0];
    EXPECT_EQ(a.summary.notes.size(), want.summary.notes.size() + 1);
  }
}

TEST(Ingest, TimeGapSplitsARunAndIsNoted) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  SweepTruth truth;
  const std::string text = MakeSweep(so, &truth);
  // Drop 1 s (50 rows) in the middle of pose run 3.
  const long long first = RowAt(truth, 3, so.rate_hz, 2.0);
  std::string out;
  size_t pos = text.find('\n', text.find("t,temp_c")) + 1;
  out = text.substr(0, pos);
  long long row = 0;
  while (pos < text.size()) {
    const size_t nl = text.find('\n', pos);
    if (row < first || row >= first + 50) out += text.substr(pos, nl + 1 - pos);
    pos = nl + 1;
    ++row;
  }
  WriteText(dir.File("a.csv"), out);
  IngestStageSummary summary;
  const PlateausArtifact a = Ingest(Defaults(), {dir.File("a.csv")}, PlanFile(dir), &summary);
  EXPECT_EQ(summary.time_gaps, 1);
  EXPECT_NEAR(summary.longest_gap_s, 1.02, 1e-9);
  ASSERT_EQ(a.plateaus[0].poses.size(), so.poses.size() + 1);
  EXPECT_EQ(a.plateaus[0].poses[3].pose, a.plateaus[0].poses[4].pose);
  EXPECT_EQ(a.plateaus[0].poses[3].n_samples + a.plateaus[0].poses[4].n_samples, 150);
  bool noted = false;
  for (const auto& n : a.summary.notes) noted |= n.find("1 time gaps") != std::string::npos;
  EXPECT_TRUE(noted);
}

// Continuous ramp (no plateaus): poses taken while the temperature rises go
// to equal-width temperature bins.
TEST(Ingest, ContinuousRampModeBinsPoses) {
  TempDir dir;
  // 20 -> 40 deg C at 1 deg C/min, a pose every 30 s (pose 4, +z).
  std::string text = "# sensor: mpu6050\n# rate_hz: 10\nt,temp_c,ax,ay,az,gx,gy,gz,pose\n";
  for (int i = 0; i < 12000; ++i) {
    const double t = i * 0.1, temp = 20 + t / 60;
    const bool settled = (i % 300) >= 100 && (i % 300) < 200;
    char line[128];
    std::snprintf(line, sizeof(line), "%.1f,%.3f,%d,%d,16384,%d,0,0,%d\n", t, temp, i % 3 - 1,
                  i % 5 - 2, i % 7 - 3, settled ? 4 : -1);
    text += line;
  }
  WriteText(dir.File("a.csv"), text);
  IngestOptions o = Defaults();
  o.plateau.ramp_bin_c = 5;
  IngestStageSummary summary;
  const PlateausArtifact a = Ingest(o, {dir.File("a.csv")}, PlanFile(dir), &summary);
  EXPECT_EQ(summary.segmentation, Segmentation::kRampBins);
  ASSERT_EQ(a.plateaus.size(), 4u);  // [20,25) [25,30) [30,35) [35,40)
  for (size_t i = 0; i < a.plateaus.size(); ++i) {
    EXPECT_EQ(a.plateaus[i].direction,
              i == 0 ? PlateauDirection::kFirst : PlateauDirection::kHeating);
    EXPECT_GE(a.plateaus[i].temp_min_c, 20 + 5.0 * static_cast<double>(i) - 1e-9);
    EXPECT_LT(a.plateaus[i].temp_max_c, 25 + 5.0 * static_cast<double>(i) + 0.2);
    EXPECT_EQ(a.plateaus[i].poses.size(), 10u);
  }
  EXPECT_EQ(a.summary.rows_used, 40 * 100);
}

TEST(Ingest, ReportsProgress) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25, 35};
  WriteText(dir.File("a.csv"), MakeSweep(so));
  IngestOptions o = Defaults();
  o.block_bytes = 65536;
  o.progress_interval_s = 0;
  std::vector<IngestProgress> calls;
  o.progress = [&](const IngestProgress& p) { calls.push_back(p); };
  Ingest(o, {dir.File("a.csv")}, PlanFile(dir), nullptr);
  ASSERT_GT(calls.size(), 3u);
  for (size_t i = 1; i < calls.size(); ++i) {
    EXPECT_GE(calls[i].bytes_done, calls[i - 1].bytes_done);
    EXPECT_GE(calls[i].rows, calls[i - 1].rows);
    EXPECT_LE(calls[i].bytes_done, calls[i].bytes_total);
    EXPECT_GE(calls[i].eta_s, 0);
  }
  EXPECT_EQ(calls.back().passes, 1);
}

// ------------------------------------------------------------ input errors
TEST(IngestErrors, PoseNotInPlanNamesFileLineAndColumn) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "t,temp_c,ax,ay,az,gx,gy,gz,pose\n0,25,1,2,3,4,5,6,-1\n0.01,25,1,2,3,4,5,6,27\n");
  const std::string e = ExpectError(
      [&] { Ingest(Defaults(), {dir.File("a.csv")}, PlanFile(dir), nullptr); }, ErrorKind::kInput,
      {dir.File("a.csv") + ":3:21: input error: pose id 27 is not in the pose plan", "--plan"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  EXPECT_EQ(e.find("WRONG"), std::string::npos) << e;
}

// A '# sensor:' line names a profile, never a file: a path there is bad data in
// the log (found by the ingest fuzzer, which saw it reported as an I/O error).
TEST(IngestErrors, SensorMetadataIsAProfileNameNotAPath) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "# sensor: adxl345_itg32/0\nt,temp_c,ax,ay,az,gx,gy,gz\n0,25,1,2,3,4,5,6\n");
  IngestOptions o = Defaults();
  ASSERT_TRUE(o.profile.empty());
  o.rate_hz = 100;
  ExpectError([&] { Ingest(o, {dir.File("a.csv")}, "", nullptr); }, ErrorKind::kInput,
              {"metadata 'sensor': 'adxl345_itg32/0' is not a profile name", "--profile"});
}

// A sample rate no IMU has (found by the ingest fuzzer: a 1.6e32 Hz
// metadata rate overflowed the detector's window size) is bad input.
TEST(IngestErrors, ImplausibleSampleRate) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "# rate_hz: 155555555555555555555555555555550\nt,temp_c,ax,ay,az,gx,gy,gz\n"
            "0,25,1,2,3,4,5,6\n");
  ExpectError([&] { Ingest(Defaults(), {dir.File("a.csv")}, "", nullptr); }, ErrorKind::kInput,
              {"sample rate 1.5555555555555555e+32 Hz is not plausible", "rate_hz"});
}

TEST(IngestErrors, TimeMustIncrease) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "t,temp_c,ax,ay,az,gx,gy,gz\n0,25,1,2,3,4,5,6\n0.02,25,1,2,3,4,5,6\n"
            "0.01,25,1,2,3,4,5,6\n");
  IngestOptions o = Defaults();
  o.rate_hz = 100;
  std::string e =
      ExpectError([&] { Ingest(o, {dir.File("a.csv")}, "", nullptr); }, ErrorKind::kInput,
                  {dir.File("a.csv") + ":4:1: input error: time does not increase"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  // Files out of order.
  WriteText(dir.File("b.csv"), "t,temp_c,ax,ay,az,gx,gy,gz\n5,25,1,2,3,4,5,6\n");
  WriteText(dir.File("c.csv"), "t,temp_c,ax,ay,az,gx,gy,gz\n1,25,1,2,3,4,5,6\n");
  e = ExpectError(
      [&] {
        Ingest(o, {dir.File("b.csv"), dir.File("c.csv")}, "", nullptr);
      },
      ErrorKind::kInput, {dir.File("c.csv") + ":2:1:", "file starts at t = 1 s", "time order"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
}

// A log of another plan (every up vector and rate reversed): each run is
// 2 g = 19.6 m/s^2 from its label on its axis (tolerance 3 (0.03 x 9.8 +
// 0.7845 + 0.34) = 4.3 m/s^2 for the MPU-6050 profile), so all are left
// out, each naming the pose of the reversed plan it is; nothing is left to
// calibrate.
// Out-of-range check options are usage errors.
TEST(IngestErrors, EveryRunLeftOutAndCheckOptions) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  WriteText(dir.File("sweep.csv"), MakeSweep(so));
  PosePlan reversed = DefaultPosePlan(so.rate_table_dps);
  for (Pose& p : reversed.poses) {
    p.up = -p.up;
    p.rate_dps = -p.rate_dps;
  }
  WriteText(dir.File("plan.csv"), FormatPosePlan(reversed));
  std::string e = ExpectError(
      [&] { Ingest(Defaults(), {dir.File("sweep.csv")}, dir.File("plan.csv"), nullptr); },
      ErrorKind::kInput,
      {"every settled pose run was left out (6;", "pose 0", "pose label, matches pose 1",
       "--no-pose-check"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  IngestOptions o = Defaults();
  o.check_pose_labels = false;
  EXPECT_EQ(Ingest(o, {dir.File("sweep.csv")}, dir.File("plan.csv"), nullptr).plateaus.size(), 1u);
  o = Defaults();
  o.pose_check_margin = 0;
  e = ExpectError([&] { Ingest(o, {dir.File("sweep.csv")}, "", nullptr); }, ErrorKind::kUsage,
                  {"pose-label check option"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  o = Defaults();
  o.clip_min_samples = 0;
  e = ExpectError([&] { Ingest(o, {dir.File("sweep.csv")}, "", nullptr); }, ErrorKind::kUsage,
                  {"clip detection option"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
}

TEST(IngestErrors, InconsistentFilesAndOptions) {
  TempDir dir;
  WriteText(
      dir.File("a.csv"),
      "# sensor: mpu6050\n# rate_hz: 100\nt,temp_c,ax,ay,az,gx,gy,gz,pose\n0,25,1,2,3,4,5,6,0\n");
  WriteText(
      dir.File("b.csv"),
      "# sensor: bmi088\n# rate_hz: 100\nt,temp_c,ax,ay,az,gx,gy,gz,pose\n1,25,1,2,3,4,5,6,0\n");
  std::string e = ExpectError(
      [&] {
        Ingest(Defaults(), {dir.File("a.csv"), dir.File("b.csv")}, "", nullptr);
      },
      ErrorKind::kInput, {dir.File("b.csv"), "metadata 'sensor' is 'bmi088' here but 'mpu6050'"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  IngestOptions o = Defaults();
  o.layout = Layout::kImuTk;
  e = ExpectError([&] { Ingest(o, {dir.File("a.csv")}, "", nullptr); }, ErrorKind::kUsage,
                  {"exactly two files"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  o = Defaults();
  o.profile = "no_such_part";
  e = ExpectError([&] { Ingest(o, {dir.File("a.csv")}, "", nullptr); }, ErrorKind::kInput,
                  {"unknown sensor profile 'no_such_part'", "mpu6050"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
  // Every row moving: nothing to calibrate from.
  WriteText(dir.File("m.csv"),
            "t,temp_c,ax,ay,az,gx,gy,gz,pose\n0,25,1,2,3,4,5,6,-1\n"
            "0.01,25,1,2,3,4,5,6,-1\n");
  e = ExpectError([&] { Ingest(Defaults(), {dir.File("m.csv")}, "", nullptr); }, ErrorKind::kInput,
                  {"no settled pose run"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
}

TEST(Ingest, GravityComesFromOptionSiteMetadataOrStandard) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  so.soak_s = 20;
  so.dwell_s = 100;
  WriteText(dir.File("a.csv"), MakeSweep(so));
  so.header_extra = "# gravity_mps2: 9.8123\n";
  WriteText(dir.File("b.csv"), MakeSweep(so));
  const std::string plan = PlanFile(dir);
  IngestOptions o = Defaults();
  IngestStageSummary s;
  EXPECT_EQ(Ingest(o, {dir.File("b.csv")}, plan, &s).gravity_mps2, 9.8123);
  EXPECT_EQ(s.gravity_source, "log metadata");
  o.has_latitude = true;
  o.latitude_deg = 45;
  o.height_m = 300;
  EXPECT_EQ(Ingest(o, {dir.File("b.csv")}, plan, &s).gravity_mps2, NormalGravity(45, 300));
  o.gravity_mps2 = 9.79;
  EXPECT_EQ(Ingest(o, {dir.File("b.csv")}, plan, &s).gravity_mps2, 9.79);
  const PlateausArtifact a = Ingest(Defaults(), {dir.File("a.csv")}, plan, &s);
  EXPECT_EQ(a.gravity_mps2, kStandardGravity);
  EXPECT_EQ(s.gravity_source, "standard gravity");
}

// ITG-3200: temp_c = 35 + (raw + 13200) / 280 on the raw register.
TEST(Ingest, RawTemperatureUsesTheProfileConversion) {
  TempDir dir;
  std::string text =
      "# sensor: adxl345_itg3200\n# temp_unit: counts\nt,temp_c,ax,ay,az,gx,gy,gz,pose\n";
  const int raw = -13200 + 280 * 10;  // 45 deg C
  for (int i = 0; i < 200; ++i) {
    text += std::to_string(i * 0.02) + "," + std::to_string(raw + (i % 3) - 1) + ",0,0,256," +
            std::to_string(i % 5) + ",0,0," + (i < 100 ? "-1" : "4") + "\n";
  }
  WriteText(dir.File("a.csv"), text);
  const PlateausArtifact a = Ingest(Defaults(), {dir.File("a.csv")}, PlanFile(dir), nullptr);
  ASSERT_EQ(a.plateaus.size(), 1u);
  EXPECT_NEAR(a.plateaus[0].temp_c, 45.0, 1e-9);
  EXPECT_NEAR(a.plateaus[0].temp_max_c, 45.0 + 1.0 / 280, 1e-9);
  const SensorProfile p = LoadProfile("adxl345_itg3200", ProfilesDir());
  EXPECT_DOUBLE_EQ(p.temperature.ToCelsius(-13200), 35);
}

TEST(Ingest, LogWithoutTemperatureIsOnePlateauOfUnknownTemperature) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  WriteText(dir.File("a.csv"), MakeSweep(so));
  IngestOptions o = Defaults();
  o.columns.source[static_cast<int>(Field::kTempC)] = "-";
  const PlateausArtifact a = Ingest(o, {dir.File("a.csv")}, PlanFile(dir), nullptr);
  ASSERT_EQ(a.plateaus.size(), 1u);
  EXPECT_FALSE(a.plateaus[0].temp_known);
  EXPECT_EQ(a.plateaus[0].temp_c, 0);
  EXPECT_TRUE(a.trace_t_s.empty());
  const std::string text = FormatPlateaus(a);
  EXPECT_NE(text.find("\"temp_known\": false"), std::string::npos);
  EXPECT_EQ(FormatPlateaus(ParsePlateaus(text, "p.json")), text);
}

// Reference-free: no pose column; the detector finds the rests and poses,
// matches them to the plan by their up vector (profile zero offset and
// sensitivity) and keeps the gyroscope samples between them.
TEST(Ingest, DetectsStaticIntervalsWithoutPoseColumn) {
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  so.poses = {0, 1, 2, 3, 5, 12, 13, 19};  // none at +z, the rest orientation
  so.soak_s = 30;
  so.dwell_s = 10;
  so.move_s = 2;
  so.pose_column = false;
  std::string text = MakeSweep(so);
  WriteText(dir.File("a.csv"), text);
  IngestOptions o = Defaults();
  // The synthetic "move" holds still at +z, so +z rests are intervals too:
  // soak, then (move, pose) x 8, then dwell: 1 + 2 x 8 intervals when every
  // rest lasts more than window + min duration (2 s > 1 + 1 s: borderline,
  // so shorten the window).
  o.detector.window_s = 0.4;
  o.detector.min_duration_s = 0.5;
  IngestStageSummary summary;
  const PlateausArtifact a = Ingest(o, {dir.File("a.csv")}, PlanFile(dir), &summary);
  EXPECT_EQ(summary.segmentation, Segmentation::kStaticDetector);
  EXPECT_EQ(summary.passes, 2);
  ASSERT_EQ(a.plateaus.size(), 1u);
  const Plateau& p = a.plateaus[0];
  std::string list;
  for (const PoseStats& s : p.poses) {
    list += std::to_string(s.pose) + " " + std::to_string(s.t_start_s) + ".." +
            std::to_string(s.t_end_s) + "\n";
  }
  ASSERT_EQ(p.poses.size(), 1 + 2 * so.poses.size()) << list;
  // Soak and first move are one +z interval; then pose, +z move, pose, ...,
  // and the dwell at +z.
  for (size_t i = 0; i < so.poses.size(); ++i) {
    EXPECT_EQ(p.poses[2 * i].pose, 4) << i;  // +z
    EXPECT_EQ(p.poses[2 * i + 1].pose, so.poses[i]) << i;
  }
  EXPECT_EQ(p.poses.back().pose, 4);
  // Motion: a segment between each pair of consecutive intervals.
  ASSERT_EQ(p.motion.size(), p.poses.size() - 1);
  for (size_t i = 0; i < p.motion.size(); ++i) {
    EXPECT_EQ(p.motion[i].from, static_cast<int>(i));
    EXPECT_EQ(p.motion[i].to, static_cast<int>(i + 1));
    EXPECT_DOUBLE_EQ(p.motion[i].t_s.front(), p.poses[i].t_end_s);
    EXPECT_DOUBLE_EQ(p.motion[i].t_s.back(), p.poses[i + 1].t_start_s);
  }
  const std::string json = FormatPlateaus(a);
  EXPECT_EQ(FormatPlateaus(ParsePlateaus(json, "p.json")), json);
}

// The real Xsens log of imu_tk: an initial static interval of about 50 s and
// about 40 hand-held poses of a few seconds.
TEST(Ingest, XsensImuTkStaticIntervals) {
  const std::string dir = std::string(CHAMBERCAL_SHARED_DIR) + "/datasets/imu_tk_xsens";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << dir << " not present";
  IngestOptions o = Defaults();
  o.layout = Layout::kImuTk;
  o.profile = "xsens_mti";
  o.gravity_mps2 = 9.81744;
  IngestStageSummary summary;
  const PlateausArtifact a =
      Ingest(o, {dir + "/xsens_acc.mat", dir + "/xsens_gyro.mat"}, "", &summary);
  EXPECT_EQ(a.summary.rows_read, 51175);
  EXPECT_EQ(a.summary.rejected.count("unmatched_timestamp"), 0u);
  ASSERT_EQ(a.plateaus.size(), 1u);
  const Plateau& p = a.plateaus[0];
  EXPECT_FALSE(p.temp_known);
  std::string list;
  for (size_t i = 0; i < p.poses.size(); ++i) {
    char buf[96];
    std::snprintf(buf, sizeof(buf), "  %2zu  %7.2f .. %7.2f s  %6.2f s\n", i, p.poses[i].t_start_s,
                  p.poses[i].t_end_s, p.poses[i].t_end_s - p.poses[i].t_start_s);
    list += buf;
  }
  std::printf("Xsens static intervals (%zu):\n%s", p.poses.size(), list.c_str());
  // The initial interval, then 38..42 poses.
  const double first = p.poses[0].t_end_s - p.poses[0].t_start_s;
  EXPECT_GT(first, 45);
  EXPECT_LT(first, 52);
  EXPECT_GE(p.poses.size() - 1, 38u) << list;
  EXPECT_LE(p.poses.size() - 1, 42u) << list;
  for (size_t i = 1; i < p.poses.size(); ++i) {
    const double d = p.poses[i].t_end_s - p.poses[i].t_start_s;
    EXPECT_GE(d, o.detector.min_duration_s);
    EXPECT_LT(d, 15);
    // |mean accel| is 1 g with the unit's factory calibration (README:
    // offsets known to tens of counts, so <= 50 counts per axis, i.e.
    // sqrt(3) * 50 / 415 = 0.21 m/s^2).
    const Eigen::Vector3d k(415, 413, 415), b(33123, 33276, 32360);
    const Eigen::Vector3d g = (p.poses[i].mean[0] - b).cwiseQuotient(k);
    EXPECT_NEAR(g.norm(), 9.81744, std::sqrt(3.0) * 50 / 415) << i;
  }
  EXPECT_EQ(p.motion.size(), p.poses.size() - 1);
  // Noise from the initial interval.
  ASSERT_TRUE(p.noise.has_value());
  EXPECT_LT(p.noise->t_start_s, 1);
}

// ------------------------------------------------------------ the command line
int RunCommand(const std::string& cmd, std::string* output) {
  FILE* pipe = ::popen((cmd + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return -1;
  char buf[4096];
  output->clear();
  while (size_t n = std::fread(buf, 1, sizeof(buf), pipe)) output->append(buf, n);
  const int status = ::pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// imu_tk pairs: a garbled line of the accelerometer file gives the artifact
// of the pair without that line (its gyroscope partner unmatched), and
// marks the static interval it lies in.
TEST(Ingest, SkippedLineOfAnImuTkPairMarksItsInterval) {
  const std::string dir = std::string(CHAMBERCAL_SHARED_DIR) + "/datasets/imu_tk_xsens";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << dir << " not present";
  TempDir tmp;
  IngestOptions o = Defaults();
  o.layout = Layout::kImuTk;
  o.profile = "xsens_mti";
  o.gravity_mps2 = 9.81744;
  const PlateausArtifact clean =
      Ingest(o, {dir + "/xsens_acc.mat", dir + "/xsens_gyro.mat"}, "", nullptr);
  ASSERT_GT(clean.plateaus[0].poses.size(), 6u);
  const PoseStats& in = clean.plateaus[0].poses[5];
  // The accelerometer line in the middle of static interval 5, garbled or deleted.
  const std::string acc = testing::ReadText(dir + "/xsens_acc.mat");
  const double t_mid = 0.5 * (in.t_start_s + in.t_end_s);
  size_t pos = 0;
  long long line = 1;
  while (true) {
    const size_t nl = acc.find('\n', pos);
    ASSERT_NE(nl, std::string::npos);
    if (std::stod(acc.substr(pos, nl - pos)) >= t_mid) break;
    pos = nl + 1;
    ++line;
  }
  const size_t end = acc.find('\n', pos) + 1;
  WriteText(tmp.File("garbled.mat"),
            acc.substr(0, pos) + acc.substr(pos, 12) + " x\n" + acc.substr(end));
  WriteText(tmp.File("deleted.mat"), acc.substr(0, pos) + acc.substr(end));
  o.bad_rows = BadLines::kSkip;
  o.unit_id = "xsens";  // (else the first file's stem)
  const PlateausArtifact want =
      Ingest(o, {tmp.File("deleted.mat"), dir + "/xsens_gyro.mat"}, "", nullptr);
  PlateausArtifact a = Ingest(o, {tmp.File("garbled.mat"), dir + "/xsens_gyro.mat"}, "", nullptr);
  // (Not EXPECT_EQ: gtest's diff of two large texts takes gigabytes.)
  EXPECT_TRUE(WithoutBadRows(a) == Canonical(want));
  ASSERT_EQ(a.summary.bad_rows_listed.size(), 1u);
  EXPECT_EQ(a.summary.bad_rows_listed[0].line, line);
  long long marked = 0;
  for (const PoseStats& st : a.plateaus[0].poses) {
    marked += st.bad_rows;
    if (st.bad_rows > 0) {
      EXPECT_EQ(st.t_start_s, in.t_start_s);
    }
  }
  EXPECT_EQ(marked, 1);
}

TEST(IngestCommand, WritesArtifactOrFailsWithoutOutput) {
  const std::string bin = CHAMBERCAL_BINARY;
  if (!std::filesystem::exists(bin)) GTEST_SKIP() << bin << " not built";
  TempDir dir;
  SweepOptions so;
  so.plateaus_c = {25};
  WriteText(dir.File("a.csv"), MakeSweep(so));
  std::string out;
  int rc = RunCommand(bin + " ingest " + dir.File("a.csv") + " --plan " + PlanFile(dir) +
                          " --gravity 9.81 -o " + dir.File("p.json"),
                      &out);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("ingest: 1 file"), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;  // one line, no progress
  EXPECT_EQ(ReadPlateaus(dir.File("p.json")).gravity_mps2, 9.81);
  // Bad input: exit 3, one message with file:line:column, no output file.
  WriteText(dir.File("bad.csv"),
            "t,temp_c,ax,ay,az,gx,gy,gz\n0,25,1,2,3,4,5,6\n0.01,25,1,2,3,4,5\n");
  rc = RunCommand(bin + " ingest " + dir.File("bad.csv") + " -o " + dir.File("q.json"), &out);
  EXPECT_EQ(rc, 3) << out;
  EXPECT_NE(out.find(dir.File("bad.csv") + ":3:18: input error: row has 7 fields"),
            std::string::npos)
      << out;
  EXPECT_FALSE(std::filesystem::exists(dir.File("q.json")));
}

// The simulator's sweep (when the simulate stage is built): every plateau and
// pose found, at the true plateau temperatures.
TEST(IngestCommand, IngestsASimulatedSweep) {
  const std::string bin = CHAMBERCAL_BINARY;
  if (!std::filesystem::exists(bin)) GTEST_SKIP() << bin << " not built";
  TempDir dir;
  std::string out;
  const int rc = RunCommand(
      bin + " simulate --rate-hz 50 --plateaus=-20,30 --hold-s 2 --gzip -o " + dir.File("sim"),
      &out);
  if (rc != 0) GTEST_SKIP() << "simulate not available: " << out;
  const std::string log = dir.File("sim/log.csv.gz");
  const PlateausArtifact a = Ingest(Defaults(), {log}, dir.File("sim/plan.csv"), nullptr);
  const TruthArtifact truth = ReadTruth(dir.File("sim/truth.json"));
  ASSERT_EQ(a.plateaus.size(), truth.plateaus.size());
  for (size_t i = 0; i < a.plateaus.size(); ++i) {
    EXPECT_EQ(a.plateaus[i].poses.size(), 27u);
    // The simulator's plateau temperature is the mean over its poses, as here.
    EXPECT_NEAR(a.plateaus[i].temp_c, truth.plateaus[i].temp_c, 0.01) << i;
    for (const PoseStats& s : a.plateaus[i].poses) EXPECT_EQ(s.n_samples, 100);
    ASSERT_TRUE(a.plateaus[i].noise.has_value());
    EXPECT_GT(a.plateaus[i].noise->t_end_s - a.plateaus[i].noise->t_start_s, 30);
  }
  EXPECT_EQ(a.summary.rows_used, static_cast<long long>(27 * 100 * truth.plateaus.size()));
}

// A logger without time and without header: six space-separated SI columns
// `ax ay az gx gy gz` at 100 Hz, the sensor at rest in six poses (10 s each)
// with 2 s quarter turns between them. --rate-hz gives the times (row /
// rate) and the static detector finds the six rests. The noise (0.01 m/s^2,
// 0.001 rad/s) is far below the turns: a 1 s window of it exceeds 4 x the
// noise floor with a probability below 1e-10, so every hold is one interval
// for any seed, and the threshold admits at most a few samples of a turn
// (within 0.03 rad of the pose) into an interval.
TEST(IngestCommand, SpaceSeparatedLogWithoutTimeTakesItsTimesFromTheRate) {
  const std::string bin = CHAMBERCAL_BINARY;
  if (!std::filesystem::exists(bin)) GTEST_SKIP() << bin << " not built";
  constexpr double kRate = 100, kHoldS = 10, kTurnS = 2, kG = 9.81;
  constexpr double kPi = 3.14159265358979323846;
  const long long hold_rows = std::llround(kHoldS * kRate),
                  turn_rows = std::llround(kTurnS * kRate);
  const std::vector<Eigen::Vector3d> ups = {Eigen::Vector3d::UnitZ(),  Eigen::Vector3d::UnitX(),
                                            Eigen::Vector3d::UnitY(),  -Eigen::Vector3d::UnitZ(),
                                            -Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitY()};
  std::mt19937_64 rng(29);
  std::normal_distribution<double> normal;
  std::string log;
  long long rows = 0;
  const auto emit = [&](const Eigen::Vector3d& accel, const Eigen::Vector3d& gyro) {
    char line[160];
    std::snprintf(line, sizeof(line), "%.5f %.5f %.5f %.6f %.6f %.6f\n",
                  accel.x() + 0.01 * normal(rng), accel.y() + 0.01 * normal(rng),
                  accel.z() + 0.01 * normal(rng), gyro.x() + 0.001 * normal(rng),
                  gyro.y() + 0.001 * normal(rng), gyro.z() + 0.001 * normal(rng));
    log += line;
    ++rows;
  };
  std::vector<long long> hold_start;
  for (size_t k = 0; k < ups.size(); ++k) {
    if (k > 0) {
      // The up vector turns from ups[k - 1] to ups[k] about n = u0 x u1 at a
      // constant rate; in the sensor frame the rate is -rate n.
      const Eigen::Vector3d n = ups[k - 1].cross(ups[k]);
      const double rate = kPi / 2 / kTurnS;
      for (long long i = 0; i < turn_rows; ++i) {
        const double angle =
            (static_cast<double>(i) + 0.5) / static_cast<double>(turn_rows) * kPi / 2;
        emit(kG * (std::cos(angle) * ups[k - 1] + std::sin(angle) * ups[k]), -rate * n);
      }
    }
    hold_start.push_back(rows);
    for (long long i = 0; i < hold_rows; ++i) emit(kG * ups[k], Eigen::Vector3d::Zero());
  }
  TempDir dir;
  WriteText(dir.File("imu.txt"), log);
  std::string out;
  const int rc = RunCommand(bin + " ingest " + dir.File("imu.txt") +
                                " --delimiter space --no-header --column t=- --column ax=#1"
                                " --column ay=#2 --column az=#3 --column gx=#4 --column gy=#5"
                                " --column gz=#6 --rate-hz 100 --accel-unit m/s^2"
                                " --gyro-unit rad/s --gravity 9.81 -o " +
                                dir.File("p.json"),
                            &out);
  ASSERT_EQ(rc, 0) << out;
  const PlateausArtifact a = ReadPlateaus(dir.File("p.json"));
  EXPECT_EQ(a.summary.rows_read, rows);
  // t = row / rate: the mean step is 1 / rate up to rounding of the sums.
  EXPECT_NEAR(a.summary.rate_hz, kRate, 1e-6);
  EXPECT_NEAR(a.summary.duration_s, static_cast<double>(rows - 1) / kRate, 1e-9);
  ASSERT_EQ(a.plateaus.size(), 1u);
  const Plateau& p = a.plateaus[0];
  EXPECT_FALSE(p.temp_known);
  ASSERT_EQ(p.poses.size(), ups.size());
  for (size_t k = 0; k < ups.size(); ++k) {
    const PoseStats& s = p.poses[k];
    // Inside the hold and at most half of each neighbouring turn, and at
    // least the hold less the detector's centred 1 s window (the rows within
    // half a window of a turn see it) and a row at each end.
    const double t0 = static_cast<double>(hold_start[k]) / kRate;
    EXPECT_GT(s.t_start_s, t0 - kTurnS / 2) << k;
    EXPECT_LT(s.t_end_s, t0 + kHoldS + kTurnS / 2) << k;
    EXPECT_GE(s.t_end_s - s.t_start_s, kHoldS - 1.0 - 2 / kRate) << k;
    EXPECT_LT(std::acos(s.mean[0].normalized().dot(ups[k])), 1.0 * kPi / 180) << k;
  }
  EXPECT_EQ(p.motion.size(), ups.size() - 1);
}

}  // namespace
}  // namespace chambercal::ingest
