// The ingest stage: logs (+ pose plan + site) -> PlateausArtifact.
//
//   PlateausArtifact a = Ingest(options, {"sweep.csv.gz"}, "plan.csv", &summary);
//   WritePlateaus(a, "plateaus.json");
//
// One streaming pass over the logs (two in reference-free mode, where the
// static-interval threshold depends on the whole log): every row is checked
// (time increasing, pose id in the plan), rejected rows are counted by reason
// (never silently dropped), settled pose runs are reduced to mean and
// covariance, the temperature is binned into a trace, and the longest static
// run of each plateau is kept for the Allan deviation. Plateaus come from the
// trace afterwards (segmentation.h). Memory does not grow with the log size.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "ingest/allan.h"
#include "ingest/log_reader.h"
#include "ingest/segmentation.h"

namespace chambercal::ingest {

struct IngestProgress {
  int pass = 1, passes = 1;  // reference-free logs are read twice
  int file_index = 0, file_count = 0;
  std::string file;
  long long bytes_done = 0;  // over all files of this pass (compressed bytes for gzip)
  long long bytes_total = 0;
  long long rows = 0;  // rows read so far in this pass
  double elapsed_s = 0;
  double mb_per_s = 0;  // input MB (1e6 bytes) per second so far
  double eta_s = 0;     // remaining time at the current rate, all passes
};

// Input layout: kChambercal (log v1, or any CSV described by
// IngestOptions::columns) or kImuTk (two headerless whitespace files
// `t x y z`: logs[0] accelerometer, logs[1] gyroscope, merged on equal
// timestamps). Text: "chambercal", "imu_tk".
enum class Layout { kChambercal, kImuTk };
// Static intervals by the detector (reference-free): kAuto when the log has
// no pose column, kOn always, kOff never. Text: "auto", "on", "off".
enum class DetectStatic { kAuto, kOn, kOff };
// How the pose runs were found and grouped (IngestStageSummary). Text:
// "pose column", "static detector", "ramp bins".
enum class Segmentation { kPoseColumn, kStaticDetector, kRampBins };

const char* SegmentationName(Segmentation segmentation);
// The enum of a text above (the CLI's spelling); false for an unknown one.
bool ParseLayout(const std::string& name, Layout* layout);
bool ParseDetectStatic(const std::string& name, DetectStatic* mode);

struct IngestOptions {
  // ---- input layout
  Layout layout = Layout::kChambercal;
  // Column mapping for Layout::kChambercal (see ColumnMapping).
  ColumnMapping columns;
  // imu_tk: timestamps of the two files match when they differ by at most
  // this [s]; rows without a partner are rejected as "unmatched_timestamp".
  double merge_tolerance_s = 1e-6;

  // ---- PX4 ULog input: a single log that starts with the ULog magic (its
  // extension does not matter). Its IMU instance (sensor_accel multi_id N
  // with the sensor_gyro instance of the same device id, else of multi_id
  // N) is merged on timestamp_sample as the imu_tk pair (merge_tolerance_s),
  // with the accelerometer's temperature; a log with neither topic reads
  // sensor_combined (no temperature). Units m/s^2 and rad/s; the device ids
  // go into the artifact.
  // ulog_instance >= 0: that instance; -1: the one with ulog_device_id when
  // that is > 0, else the only one (an input error listing the instances
  // with their device ids and sample counts when there are several).
  // ---- ArduPilot DataFlash input: a single log whose first message is an
  // FMT (its extension does not matter). The IMU instance (the IMU
  // message's I) is chosen by ulog_instance and ulog_device_id as above
  // (device id: its INS_ACC*_ID parameter); accelerometer, gyroscope and T
  // come in one message. Units m/s^2 and rad/s; the device ids (INS_ACC*_ID,
  // INS_GYR*_ID) go into the artifact.
  int ulog_instance = -1;
  long long ulog_device_id = 0;

  // ---- units and identity (empty = from the log's metadata)
  // Output units per sensor ("counts", "m/s^2", "g", "mg", "rad/s", "deg/s"):
  // metadata accel_unit / gyro_unit, else "counts".
  std::string accel_unit, gyro_unit;
  // "c" (degrees Celsius) or "counts" (raw register, converted with the
  // profile's temperature conversion): metadata temp_unit, else "c".
  std::string temp_unit;
  // Unit id: metadata "unit", else the first log's file stem.
  std::string unit_id;
  // Sensor profile name or path: metadata "sensor", else none (no saturation
  // check, no pose matching for raw counts).
  std::string profile;
  // Folder of the profile files (empty = DefaultProfilesDir()).
  std::string profiles_dir;
  // Nominal sample rate [Hz]; 0 = metadata rate_hz, else the median of the
  // first 2000 time steps. A log without a time column (columns: t "-", or
  // no "t" in the header) has t = row / rate_hz unless columns.rate_hz is set.
  double rate_hz = 0;

  // ---- site
  // Local gravity [m/s^2] when > 0; else WGS84 normal gravity at
  // latitude_deg/height_m when has_latitude; else the log's gravity_mps2
  // metadata; else standard gravity (noted in the summary).
  double gravity_mps2 = 0;
  bool has_latitude = false;
  double latitude_deg = 0;
  double height_m = 0;

  // ---- row checks
  // A step between consecutive rows larger than max_gap_periods nominal
  // periods is a time gap: runs, static intervals and motion segments end
  // there (counted in the summary).
  double max_gap_periods = 5;
  // temp_c outside [temp_min_c, temp_max_c] [deg C] is a glitch.
  double temp_min_c = -80, temp_max_c = 200;
  // temp_c further than max_temp_step_c + max_temp_rate_c_per_s * dt from the
  // last accepted value is a glitch [deg C, deg C/s], unless
  // temp_glitch_reanchor_rows consecutive rows agree on the new level (then
  // the level is accepted from there on).
  double max_temp_step_c = 2.0;
  double max_temp_rate_c_per_s = 0.5;
  int temp_glitch_reanchor_rows = 20;
  // Reject rows with an axis at or beyond the profile's output limits.
  bool check_saturation = true;

  // ---- bad lines (a data line that is not a row: too few or too many
  // fields, a field that is not a finite number, a bad pose id, binary data)
  // kFail: the first is an input error naming its file, line and column.
  // kSkip: each is left out, counted by reason and the first 10 listed
  // with file, line and column (summary; plateaus.json summary.bad_rows and
  // bad_rows_listed); they are not rows, so not in rows_read; a pose
  // run with one between its rows keeps its good rows and is marked
  // (PoseStats::bad_rows; imu_tk: a line of either file between two merged
  // rows of the run). A time that does not increase stays an error in
  // both modes: after one corrupt, too large t every good row would be
  // "not increasing" and skipped. In both modes a last line cut short by
  // the end of its file (no line break, too few fields or a field that is
  // not a number) is dropped and noted.
  BadLines bad_rows = BadLines::kFail;
  // kSkip: more bad lines than this over all logs is an input error naming
  // the count and the first bad line.
  long long max_bad_rows = 1000;

  // ---- pose-label check (a pose column and a plan)
  // Each settled run's accelerometer and gyroscope means, converted to SI
  // under the profile's nominal calibration (counts: (mean - zero_counts) /
  // sensitivity; SI-like units: through the unit), are compared per axis
  // with its plan pose's input u (g up; the rate). Within its typical
  // spreads a part reads (1 + e) u_k + b_k + m . u with |e| <= the profile's
  // sensitivity_tolerance, |b_k| <= zero_offset_si and |m| <=
  // sin(pose_check_misalignment_deg) (mounting on the fixture), so an axis
  // may differ by
  //   tol_k = pose_check_margin (sens_tol |u_k| + zero_offset_si
  //           + sin(misalignment) |u|) + lever + pose_check_sigmas sigma_k
  // with lever = |omega|^2 pose_check_lever_arm_m for the accelerometer of a
  // spinning pose (|omega x (omega x r)| <= |omega|^2 |r|) and sigma_k the
  // standard deviation of the mean (sqrt(cov_kk / n), white noise). The
  // margin covers that "typical" spreads are not maxima and that offsets and
  // sensitivities drift over the chamber's range. A run off by more on any
  // axis (a fixture that ran the plan out of step, a log of another plan) is
  // left out ("pose_label"), named with the plan pose nearest to its means
  // (least sum of (difference / tol)^2 over both sensors). On when a sensor
  // profile is known; without one the check is off (said in the summary).
  bool check_pose_labels = true;
  double pose_check_margin = 3;
  double pose_check_misalignment_deg = 2;
  double pose_check_lever_arm_m = 0.1;
  double pose_check_sigmas = 6;

  // ---- clipping found from the data (every settled run)
  // A run is clipped on an axis when its maximum (minimum) there equals the
  // highest (lowest) value of that axis over all settled runs of the log and
  // either (a) it sits at that value (the same code: within half a quantum)
  // for at least clip_min_s [s] of consecutive samples (and at least
  // clip_min_samples), or (b) its variance is at most quantum^2 / 4
  // (collapsed to the quantisation floor: it alternates between two adjacent
  // codes at most) with its mean within one quantum of the value. The quantum
  // is one count for count logs, the profile's nominal LSB in SI-like units,
  // else 0 (the same value exactly). An axis whose whole log spans at most
  // one quantum is not judged (a dead or constant channel). Such runs are
  // left out ("clipped") and named with the axes and values. With Gaussian
  // noise of sigma per sample no code holds more than q / (sigma sqrt(2 pi))
  // of the samples, so (a) fires on clean data with probability at most
  // n (q / (sigma sqrt(2 pi)))^L (L the stretch), and (b) needs the sample
  // variance at a fraction of its expectation sigma^2 + q^2 / 12: both are
  // negligible for sigma >= 0.7 q (true of the profiles' parts at their
  // rates). A quieter axis at the top of its range looks clipped; a run only
  // partly clipped (its mean within ~2 sigma of the clip level) is not found.
  bool detect_clipping = true;
  double clip_min_s = 1.0;
  long long clip_min_samples = 20;

  // ---- pose runs
  // Runs shorter than min_run_s [s] or min_run_samples are rejected
  // ("short_run").
  double min_run_s = 0.5;
  long long min_run_samples = 10;
  // Rows in the first settle_s [s] of every run are rejected ("settling").
  double settle_s = 0;

  // ---- segmentation
  PlateauOptions plateau;
  // Static intervals by the detector (see DetectStatic).
  DetectStatic detect_static = DetectStatic::kAuto;
  StaticDetectorOptions detector;
  // A detected interval whose gyroscope mean lies more than this [deg/s]
  // from the resting level around it turns (a rate-table spin) and counts as
  // motion (StaticDetectorOptions::max_turn_rate; 0: not checked). Resting
  // gyroscope means differ by the offset's drift and g-sensitivity, a small
  // fraction of a deg/s between neighbouring intervals; rate-table rates are
  // tens of deg/s.
  double max_static_rate_dps = 2.0;
  // Detected intervals match the plan pose with the nearest up vector when
  // within this angle [deg]; others keep pose -1.
  double max_match_angle_deg = 15;
  // Reference-free: keep the gyroscope samples between static intervals.
  bool keep_motion = true;
  // At most this many motion samples in the artifact (later segments are
  // left out and noted).
  size_t max_motion_samples = size_t{1} << 23;

  // ---- noise
  AllanOptions allan;
  // Points per axis kept of a static run for its Allan deviation, rounded
  // down to a power of two (at least 2 x allan.min_samples). A longer run is
  // averaged in blocks of 2, 4, ... samples so that all of it enters in this
  // many points; the curve then starts at tau = block / rate. At most three
  // such buffers (6 axes of floats: 1.5 MB each at the default) are alive,
  // whatever the log size.
  size_t allan_max_points = size_t{1} << 16;
  // Pose-column logs: rests labelled -1 (e.g. the soak before the first
  // pose) are static intervals too. They are found with the detector's
  // window, factor and quantile on a trailing window (floor from the rows so
  // far), restart when the mean temperature of a window differs from the
  // rest's mean before it by more than plateau.edge_tolerance_c / 2, must
  // last detector.min_duration_s, and qualify for the plateau's
  // noise statistics when their accelerometer and gyroscope variances are at
  // most rest_variance_factor x the median of the plateau's static pose runs
  // and their gyroscope mean lies within rest_gyro_sigmas sample standard
  // deviations of the runs' median (at rest, not turning) and, with
  // detect_clipping, no axis's variance is at the quantisation floor
  // (clipped: its Allan deviation would be zero).
  bool noise_from_rests = true;
  // Rows per evaluation of the rests' trailing-window variances: each row
  // takes the verdict of the last window that ended at or before it, and the
  // window is a whole number of strides (the detector's window rounded).
  // 0: a 64th of the window, 1 to 8 rows (8 from 512 Hz at the 1 s
  // default); 1: every row. A rest then starts up to stride - 1 rows later
  // than with 1, or earlier by the window's rounding; its end rolls back by
  // one or two windows anyway.
  size_t rest_stride = 0;
  double rest_variance_factor = 3.0;
  double rest_gyro_sigmas = 10.0;

  // ---- trace
  double trace_bin_s = 1.0;  // temperature trace bin [s] before decimation
  // At most this many bins (56 bytes each) are kept: a longer log merges
  // neighbouring bins pairwise (trace_bin_s doubles), so the trace's memory,
  // 3.7 MB at the default (18 h at 1 s bins), does not grow with the log.
  size_t trace_max_bins = size_t{1} << 16;
  size_t trace_points = 2000;  // at most this many points in the artifact

  // ---- reading
  int threads = 0;                  // LogReaderOptions::threads
  size_t block_bytes = 512u << 10;  // LogReaderOptions::block_bytes
  size_t max_line_bytes = 1u << 20;

  // ---- progress (called from the calling thread at most every
  // progress_interval_s; nothing is printed by the library)
  std::function<void(const IngestProgress&)> progress;
  double progress_interval_s = 0.5;
};

struct IngestStageSummary {
  std::vector<std::string> files;
  long long bytes = 0;  // input bytes on disk
  int passes = 0;
  long long rows_read = 0, rows_used = 0;
  std::map<std::string, long long> rejected;
  Segmentation segmentation = Segmentation::kPoseColumn;
  int plateaus = 0;
  int pose_runs = 0;         // runs that entered the artifact
  int static_intervals = 0;  // detector mode: intervals found at rest
  int turning_intervals = 0;  // detector mode: quiet intervals that turned
  int motion_segments = 0;
  // Plateaus with noise statistics, the rows of their static intervals, and
  // how many of those are rows labelled moving (pose -1) in a pose-column
  // log: counted under rejected["moving"] (no pose), used for the noise.
  int noise_plateaus = 0;
  long long noise_rows = 0, noise_rows_labelled_moving = 0;
  double detector_noise_floor = 0, detector_threshold = 0;
  long long time_gaps = 0;
  double longest_gap_s = 0;
  double gravity_mps2 = 0;
  std::string gravity_source;
  std::string profile;
  double rate_hz = 0;
  double seconds = 0;   // wall time
  double mb_per_s = 0;  // input MB per second (all passes)
  std::vector<std::string> notes;
  // Data lines that are not rows (PlateausArtifact::summary.bad_rows):
  // per reason, and the first ones.
  std::map<std::string, long long> bad_rows;
  std::vector<BadRow> bad_rows_listed;
  // Pose runs left out (PlateausArtifact::summary.excluded_poses), and
  // whether each check ran ("on", or "off (<why>)").
  std::vector<ExcludedPose> excluded_poses;
  std::string pose_check, clip_check;
  // The pose-label check was asked for and had a plan and a pose column,
  // but no nominal calibration (no profile, or a unit not known).
  bool pose_check_unresolved = false;
  // What the caller should show beside the one-line report (a last line
  // cut short and dropped); also among the notes.
  std::vector<std::string> warnings;

  // One line: rows, plateaus, poses, rejections, bad lines, throughput.
  std::string BriefReport() const;
  // Several lines with every count.
  std::string FullReport() const;
};

// Runs the stage. `logs` in time order (several files of one sweep, or for
// Layout::kImuTk exactly the accelerometer and the gyroscope file);
// `plan_path` may be empty. Throws chambercal::Error: kInput for bad logs or
// plans (file:line:column), kUsage for inconsistent options, kIo.
PlateausArtifact Ingest(const IngestOptions& options, const std::vector<std::string>& logs,
                        const std::string& plan_path, IngestStageSummary* summary);

// Unit conversion factor from SI (m/s^2 or rad/s) to a unit name, or 0 for
// "counts" and unknown names. Exposed for tests.
double SiToUnit(const std::string& unit, bool accel, double gravity_mps2);

}  // namespace chambercal::ingest
