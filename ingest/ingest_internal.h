// What the steps of ingest::Ingest hand each other (internal to the stage):
//
//   ResolveInputs (ingest_inputs.cc)       options + first log -> ResolvedInputs
//   passes over the rows (ingest.cc)       -> PassResults
//   AssemblePlateaus (assemble_plateaus.cc) runs + trace -> AssembledPlateaus
//   the artifact and the summary (ingest.cc)
#pragma once

#include <algorithm>
#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/gravity.h"
#include "core/pose_plan.h"
#include "core/profile.h"
#include "ingest/ingest.h"

namespace chambercal::ingest::internal {

inline constexpr double kPi = 3.14159265358979323846;

// Rejection reasons (keys of IngestSummary::rejected).
enum Reason : int {
  kMoving = 0,
  kSaturated,
  kTempGlitch,
  kSettling,
  kShortRun,
  kOutsidePlateau,
  kUnmatched,
  kClipped,    // whole runs (ExcludedPose)
  kPoseLabel,  // whole runs (ExcludedPose)
  kNumReasons
};
const char* ReasonName(int r);

// Where local gravity came from (IngestOptions::gravity_mps2).
enum class GravitySource { kOption, kLatitude, kMetadata, kStandard };

// Options resolved from the first file's metadata.
struct Resolved {
  bool has_pose = false, has_temp = false, has_chamber = false;
  bool detector = false;  // runs from the static detector (else the pose column)
  bool temp_raw = false;
  std::optional<SensorProfile> profile;
  std::array<std::string, 2> units{"counts", "counts"};
  bool saturation = false;
  std::array<double, 6> lo{}, hi{};
  // StaticDetectorOptions::max_turn_rate in gyroscope output units (zero:
  // the turning of quiet intervals is not checked).
  std::array<double, 3> max_turn_rate{0, 0, 0};
  double rate_hz = 0;
  double gravity = kStandardGravity;
  GravitySource gravity_from = GravitySource::kStandard;
  std::string gravity_source;  // for the summary
  // IngestOptions::check_pose_labels / detect_clipping as resolved (off
  // without what they need; the summary says why), and the output quantum
  // per axis (clipping: 1 for counts, the nominal LSB, else 0).
  bool pose_check = false, clip_check = false;
  bool pose_check_unresolved = false;  // IngestStageSummary::pose_check_unresolved
  std::string pose_check_state = "off", clip_check_state = "off";
  std::array<double, 6> quantum{};
};

// Everything known before the first row: the plan, each log's column
// mapping, the first log's header, the resolved options and the notes so far.
struct ResolvedInputs {
  // Two row streams merged on equal timestamps: the imu_tk pair, or a ULog
  // file's accelerometer and gyroscope topics (both streams from logs[0]).
  bool imu_tk = false;
  bool ulog = false;
  std::array<uint32_t, 2> device_ids{0, 0};  // ULog, DataFlash: accelerometer, gyroscope
  int imu_instance = -1;                     // DataFlash: the IMU instance read
  std::optional<PosePlan> plan;
  std::vector<ColumnMapping> mappings;  // one per log
  LogHeader first;
  Resolved r;
  std::vector<std::string> notes;
};

// Checks the options against the logs (kUsage errors), reads the plan and the
// first log's header, and resolves profile, units, gravity, saturation
// limits and rate.
ResolvedInputs ResolveInputs(const IngestOptions& o, const std::vector<std::string>& logs,
                             const std::string& plan_path);

// Bad lines listed in the summary (IngestOptions::bad_rows).
inline constexpr size_t kListedBadRows = 10;

// Counts the data lines the readers left out (RowBatch::skipped) by reason,
// lists the first kListedBadRows and enforces IngestOptions::max_bad_rows.
// Every pass reads the same lines: Reset() at the start of each, and the
// tally after the last is the run's.
class BadRowTally {
 public:
  explicit BadRowTally(long long max_bad_rows) : max_(max_bad_rows) {}
  void Reset() { *this = BadRowTally(max_); }
  // The skipped lines of `batch` of `reader`. Throws kInput when the bad
  // lines (cut-short last lines not counted) exceed the maximum.
  void Add(const LogReader& reader, const RowBatch& batch);
  const std::array<long long, kNumBadLineReasons>& counts() const { return counts_; }
  const std::vector<BadRow>& listed() const { return listed_; }
  // One note per last line cut short.
  const std::vector<std::string>& cut_notes() const { return cut_notes_; }

 private:
  long long max_;
  long long skipped_ = 0;  // lines counted against max_
  BadRow first_;           // the first of them
  std::array<long long, kNumBadLineReasons> counts_{};
  std::vector<BadRow> listed_;
  std::vector<std::string> cut_notes_;
};

// The reader options of a log with `mapping`.
LogReaderOptions ReaderOptions(const IngestOptions& o, const ColumnMapping& mapping);

// Per axis of one run (IngestOptions::detect_clipping): its highest and
// lowest value and the longest stretch of consecutive samples at each (the
// same code: within half a quantum). A new extreme restarts the count.
struct RunExtremes {
  std::array<double, 6> hi{}, lo{};
  std::array<long long, 6> hi_run{}, lo_run{}, hi_best{}, lo_best{};
  bool any = false;

  void Add(const std::array<double, 6>& v, const std::array<double, 6>& quantum) {
    if (!any) {
      hi = lo = v;
      hi_run = lo_run = hi_best = lo_best = {1, 1, 1, 1, 1, 1};
      any = true;
      return;
    }
    for (int i = 0; i < 6; ++i) {
      Side(v[i], quantum[i], &hi[i], &hi_run[i], &hi_best[i], 1);
      Side(v[i], quantum[i], &lo[i], &lo_run[i], &lo_best[i], -1);
    }
  }

 private:
  // sign +1: the highest value; -1: the lowest.
  static void Side(double x, double q, double* ext, long long* run, long long* best, int sign) {
    const double d = sign * (x - *ext);
    if (d > 0) {
      *ext = x;
      *run = *best = 1;
    } else if (d >= -q / 2) {
      *best = std::max(*best, ++*run);
    } else {
      *run = 0;
    }
  }
};

// A closed settled run (pose run or static interval).
struct RunRecord {
  PoseStats stats;
  RunExtremes extremes;
  double temp_min = 0, temp_max = 0;
  bool is_static = false;
  std::optional<NoiseStats> noise;
};

// A motion segment between two stored runs.
struct MotionRecord {
  size_t from_run = 0, to_run = 0;
  MotionSegment segment;
};

// What the passes over the rows leave.
struct PassResults {
  TemperatureTrace trace;
  std::vector<RunRecord> runs;
  std::vector<RunRecord> rests;  // pose-column logs: candidates for the noise statistics
  std::vector<MotionRecord> motion;
  std::array<long long, kNumReasons> rejected{};
  long long rows_read = 0;  // rows of the counting pass, unmatched imu_tk rows included
  long long gaps = 0;
  double longest_gap = 0;
  double first_t = 0, last_t = 0;
  double mean_rate = 0;  // from the steps between rows; 0 when unknown
  size_t intervals_found = 0;
  int intervals_turning = 0;
  double noise_floor = 0, threshold = 0;
  long long motion_dropped = 0;
  bool motion_capped = false;
};

// The plateaus built from the runs.
struct AssembledPlateaus {
  std::vector<Plateau> plateaus;
  long long rows_used = 0;
  int motion_kept = 0;
  int noise_plateaus = 0;
  long long noise_rows = 0, noise_rows_labelled_moving = 0;
  bool ramp_bins = false;  // continuous-ramp mode grouped the runs
  std::vector<ExcludedPose> excluded;  // runs left out by CheckRuns, time order
};

// Groups the runs into plateaus (by the trace's stable spans, or ramp bins),
// matches detected intervals to plan poses, picks each plateau's noise
// interval and attaches the motion segments; runs outside every plateau are
// counted in res->rejected, notes appended to in->notes. Throws kInput when
// there is no run or no plateau.
AssembledPlateaus AssemblePlateaus(const IngestOptions& o, const std::vector<std::string>& logs,
                                   ResolvedInputs* in, PassResults* res);

// The runs ingest leaves out (pose_checks.cc): clipped runs
// (IngestOptions::detect_clipping) and runs whose means do not match their
// label (check_pose_labels), one entry per run index (nullopt: kept).
// Plateau indices are left for the caller.
std::vector<std::optional<ExcludedPose>> CheckRuns(const IngestOptions& o, const ResolvedInputs& in,
                                                   const std::vector<RunRecord>& runs);
// Resolves Resolved::pose_check, clip_check and quantum (pose_checks.cc).
void ResolveChecks(const IngestOptions& o, ResolvedInputs* in);

// ---- small helpers shared by the steps
// The metadata value of `key`, or nullptr when absent or empty.
const std::string* Meta(const std::map<std::string, std::string>& m, const char* key);
// v with `digits` decimals.
std::string Fixed(double v, int digits);
// Unit name in canonical spelling ("m/s2" -> "m/s^2", "dps" -> "deg/s", ...).
std::string NormUnit(std::string u);

}  // namespace chambercal::ingest::internal
