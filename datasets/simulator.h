// `chambercal simulate`: a virtual temperature chamber, tumble / rate-table
// fixture and IMU that write a chambercal log v1 with its ground truth.
//
// A sweep visits each chamber setpoint in turn:
//   ramp    the chamber moves at ramp_c_per_min; the unit rests at +z (pose -1);
//   soak    the chamber holds; the sensor's temperature approaches it (first-
//           order lag + self-heating, see datasets/chamber.h) until its rate is
//           below settle_c_per_min (pose -1);
//   noise   noise_interval_s more at rest at +z, labelled -1: the static
//           interval from which ingest computes noise statistics (Allan
//           deviation). It is the last stretch of rest before the first pose;
//           its times are in SimulateSummary::plateaus;
//   tumble  the fixture runs the pose plan (datasets/fixture_motion.h): each
//           pose held hold_s and labelled with its id once settled (for rate
//           poses: once the constant rate is reached), -1 while moving;
//   dwell   dwell_after_s at rest at +z (pose -1) before the chamber moves on.
// A short rest (tail_s) ends the log.
//
// Sensor model (core/sensor_model.h, paper eq. 3-4), per sample and sensor:
//   out = stage(K inv(T) s_true + b + n),  n ~ N(0, sigma^2 I per axis)
// with s_true = gravity_mps2 * up [m/s^2] or the body rate [rad/s] (platform
// frame), the 12 parameters evaluated at the sensor's true temperature of that
// sample from the unit's cubics (datasets/unit_model.h), sigma = noise density
// * sqrt(rate_hz) (Allan convention: sigma_allan(tau) = density / sqrt(tau)),
// and stage() rounding to integer counts and clamping to the register range
// (count mode) or only clamping (SI mode). Optional effects outside that
// model (lever arm, g-sensitivity, clipping, quadratic scale, a mislabelled
// pose) are listed in SimulateOptions; all are off by default.
//
// Log columns: t,temp_c,ax,ay,az,gx,gy,gz,pose,chamber_c (the last two can be
// left out). t = i / rate_hz
// (shortest round-trip decimal); temp_c the sensor's temperature reading: true
// die temperature + N(0, temp_noise_c^2), rounded to temp_decimals decimals
// (a real sensor's temperature output is quantised; 0.01 °C by default);
// chamber_c the chamber air rounded to chamber_decimals. Outputs are integers
// in count mode, shortest round-trip decimals in SI mode.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/gravity.h"
#include "core/pose_plan.h"
#include "datasets/chamber.h"
#include "datasets/fixture_motion.h"
#include "datasets/unit_model.h"

namespace chambercal {

// The log file's format (SimulateOptions::format). Text: "csv", "ulog",
// "dataflash".
enum class LogFormat { kCsv, kUlog, kDataflash };

struct SimulateOptions {
  // Seed of the unit's parameters and of all noise; same seed, same bytes.
  uint64_t seed = 1;
  // Unit id written in the log (`# unit:`); empty: "sim-<seed>".
  std::string unit_id;
  // Sample rate of both sensors and of the log [Hz].
  double rate_hz = 100.0;
  // Local gravity magnitude [m/s^2] seen by the accelerometer.
  double gravity_mps2 = kStandardGravity;
  // Write SI outputs (m/s^2, rad/s; K = 1 ± errors, b in SI, no rounding)
  // instead of raw counts.
  bool si_units = false;
  // The chip type the unit is drawn from.
  ChipModel chip = Adxl345Itg3200();
  // Use this unit instead of drawing one from `chip` and `seed` (its units,
  // noise density and coefficients; rate_hz and gravity are taken from these
  // options and plateaus are recomputed).
  std::optional<TruthArtifact> truth;

  // Chamber schedule and thermal behaviour.
  ChamberOptions chamber;
  // Rest at +z after the sensor has settled, before the tumble: the noise-
  // statistics interval (labelled -1) [s].
  double noise_interval_s = 40.0;
  // Rest at +z after each tumble before the chamber leaves the setpoint
  // (labelled -1) [s]: the chamber program's dwell. It also gives plateau
  // detectors that fit the temperature slope over a window stable data past
  // the last pose.
  double dwell_after_s = 60.0;
  // Rest at the end of the log after the last plateau's dwell [s].
  double tail_s = 5.0;

  // Rate-table rate of the default 27-pose plan [deg/s].
  double rate_table_dps = 100.0;
  // Pose plan; unset: DefaultPosePlan(rate_table_dps). Rate poses must turn
  // about their up axis.
  std::optional<PosePlan> plan;
  // Fixture timing (hold_s, move speed, spin-up, settling).
  FixtureOptions fixture;

  // Standard deviation of the temperature reading's noise [°C].
  double temp_noise_c = 0.01;
  // Decimals of temp_c in the log (the reading's quantum is 10^-decimals °C);
  // negative: full precision.
  int temp_decimals = 2;
  // Decimals of chamber_c in the log; negative: full precision.
  int chamber_decimals = 2;

  // Write the optional log columns: `pose` (without it the log is one for
  // reference-free calibration) and `chamber_c`.
  bool pose_column = true;
  bool chamber_column = true;

  // Write log.csv.gz instead of log.csv (deterministic gzip: no name, mtime 0).
  bool gzip = false;
  // kUlog: write the log as a PX4 ULog file, log.ulg, instead (datasets/
  // ulog_writer.h): sensor_accel and sensor_gyro instance 0 with
  // ulog_device_id, one timestamp_sample per row (t in whole microseconds),
  // the outputs and temp_c as floats. ULog has no pose nor chamber field:
  // needs si_units, pose_column and chamber_column false, no gzip.
  // kDataflash: an ArduPilot DataFlash log, log.bin (datasets/
  // dataflash_writer.h): IMU messages of instance 0 (TimeUS in whole
  // microseconds, outputs and T as floats) and the parameters INS_ACC_ID and
  // INS_GYR_ID = ulog_device_id (INS_ACC<n + 1>_ID ... for instance n > 0);
  // the same needs as kUlog.
  LogFormat format = LogFormat::kCsv;
  uint32_t ulog_device_id = 1;
  // kDataflash: the IMU instance (I) of the messages, 0..2.
  int dataflash_instance = 0;
  // zlib compression level 1 (fast) .. 9 (small).
  int gzip_level = 6;

  // Rig and sensor effects outside the calibration model, each off by
  // default (with all off the output is byte-identical to a run without
  // them); for testing that a wrong model is detected, not hidden.
  //
  // Position of the IMU relative to the rate-table axis, platform frame [m]:
  // the accelerometer's input is the specific force f = g up + omega x (omega
  // x r) (centripetal term; the tangential term domega/dt x r during spin-ups
  // and moves is left out: those samples are not labelled with a pose).
  Eigen::Vector3d lever_arm_m = Eigen::Vector3d::Zero();
  // Gyroscope g-sensitivity, input-referred [rad/s per m/s^2]: the
  // gyroscope's input is omega + K_g f (so out = K inv(T) (omega + K_g f) + b).
  Eigen::Matrix3d g_sensitivity = Eigen::Matrix3d::Zero();
  // Clipping: outputs saturate at +-N counts (N / nominal sensitivity in SI
  // mode), when that is inside the register range; 0 = off.
  double accel_clip_counts = 0;
  double gyro_clip_counts = 0;
  // Second-order scale term per sensor (index by Sensor) and axis: with u =
  // K inv(T) s_true (output units, before offset and noise) and FS the
  // register's positive limit (output units), the output is
  //   u_a + q_a u_a^2 / FS_a + b_a + noise,
  // i.e. q_a is the error as a fraction of full scale at full-scale input.
  std::array<Eigen::Vector3d, 2> quadratic_scale{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  // A mislabelled pose: in plateau `plateau` (index into the setpoints), the
  // hold of pose `pose` is written with the label `as_pose` (the truth and
  // the motion are those of `pose`). plateau < 0 = off.
  struct Mislabel {
    int plateau = -1;
    int pose = -1;
    int as_pose = -1;
  };
  Mislabel mislabel;

  // Called about every million rows with (rows so far, t [s]); may be empty.
  std::function<void(long long rows, double t_s)> progress;
};

// What happened at one plateau.
struct SimulatedPlateau {
  double setpoint_c = 0;
  double t_ramp_start_s = 0;    // chamber leaves the previous setpoint
  double t_soak_start_s = 0;    // chamber reaches this setpoint
  double t_noise_start_s = 0;   // sensor settled; noise interval begins
  double t_tumble_start_s = 0;  // noise interval ends; first move begins
  double t_tumble_end_s = 0;    // back at rest at +z after the last pose
  bool settled = true;          // false: max_soak_s ran out first
  // True sensor temperature over the settled pose samples [°C].
  double temp_mean_c = 0, temp_min_c = 0, temp_max_c = 0;
  long long pose_samples = 0;  // samples labelled with a pose id
};

struct SimulateSummary {
  std::string unit_id;
  uint64_t seed = 0;
  double rate_hz = 0;
  long long rows = 0;
  double duration_s = 0;  // t of the last row
  std::vector<SimulatedPlateau> plateaus;
  // Outputs clamped by the register range, per sensor (axis samples).
  std::array<long long, 2> saturated_samples{0, 0};
  // Files written (empty for SimulateRows) and the log's sizes.
  std::vector<std::string> files;
  long long log_text_bytes = 0;  // CSV text, before compression
  long long log_file_bytes = 0;  // on disk
  double elapsed_s = 0;          // wall-clock time of the run
  std::vector<std::string> warnings;

  std::string BriefReport() const;
};

// One generated sample, with the true inputs for tests.
struct SimRow {
  long long index = 0;
  double t_s = 0;
  double chamber_c = 0;       // chamber air, unrounded
  double sensor_c = 0;        // true die temperature
  double temp_reading_c = 0;  // what the log's temp_c holds (noisy, rounded)
  int pose = -1;
  int plateau = -1;  // index into the setpoints, -1 during ramps
  // Sensor outputs (after rounding / clamping) and the true inputs, per sensor.
  std::array<Eigen::Vector3d, 2> out;
  // m/s^2, rad/s; platform frame: specific force (with the lever arm's
  // centripetal term) and rate (plus K_g f).
  std::array<Eigen::Vector3d, 2> s_true;
};

// The unit a run uses: options.truth, or DrawTruth(options.chip, options.seed,
// ...). Plateaus are left empty.
TruthArtifact UnitTruth(const SimulateOptions& options);

// Generates the sweep without writing files, calling `sink` for every row in
// time order. `truth` receives the plateau truths (setpoint, mean sensor
// temperature over the settled poses, the 24 parameters there).
SimulateSummary SimulateRows(const SimulateOptions& options, TruthArtifact* truth,
                             const std::function<void(const SimRow&)>& sink);

// Generates the sweep into `out_dir` (created when missing): log.csv (or
// log.csv.gz), plan.csv and truth.json, each written atomically. Throws
// chambercal::Error.
SimulateSummary Simulate(const SimulateOptions& options, const std::string& out_dir);

// The log's leading "# key: value" lines and header row.
std::string FormatLogPreamble(const SimulateOptions& options, const TruthArtifact& truth);

// Fast path for Monte-Carlo studies: for every pose of `plan`, generates
// `samples_per_pose` samples at the constant sensor temperature `temp_c` from
// the same noise and output model as the log (noise at truth.rate_hz, rounding
// and clamping by `stage`) and returns their statistics as ingest would:
// sample mean and sample covariance (divisor n - 1). Times are consecutive
// holds of samples_per_pose / rate_hz. Deterministic for a seed.
std::vector<PoseStats> SimulatePoseStats(const TruthArtifact& truth, const PosePlan& plan,
                                         double temp_c, int samples_per_pose, uint64_t seed,
                                         const OutputStage& stage);
// As above with the ADXL345 + ITG-3200 output stage (count or SI mode from
// truth.units).
std::vector<PoseStats> SimulatePoseStats(const TruthArtifact& truth, const PosePlan& plan,
                                         double temp_c, int samples_per_pose, uint64_t seed);

// A complete plateaus artifact from the fast path: one plateau per temperature
// (plateau i uses seed SimMixSeed(seed, i)), as if ingest had read a sweep of
// `truth` (whose plateaus are set to the given temperatures).
PlateausArtifact SimulatePlateaus(TruthArtifact* truth, const PosePlan& plan,
                                  const std::vector<double>& temps_c, int samples_per_pose,
                                  uint64_t seed, const std::string& unit_id = "sim");

}  // namespace chambercal
