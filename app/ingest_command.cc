// chambercal ingest [options] LOG... [--plan plan.csv] -o plateaus.json
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "core/profile.h"
#include "core/text_util.h"
#include "ingest/dataflash_reader.h"
#include "ingest/ingest.h"
#include "ingest/ulog_reader.h"

namespace chambercal::app {
namespace {

struct IngestArgs {
  std::vector<std::string> logs;
  std::string plan;
  std::string output;
  std::string accel_file, gyro_file;
  std::string instance;  // ULog: "", N or "all"
  std::vector<std::string> columns;
  std::string layout = "chambercal", detect_static = "auto", bad_rows = "fail";  // parsed in Run
  std::string delimiter = ",";
  bool no_header = false;
  double latitude_deg = 0;
  bool no_saturation_check = false;
  bool no_pose_check = false, no_clip_detect = false;
  bool no_motion = false;
  bool full_summary = false;
  double block_mib = 0.5;
  ingest::IngestOptions options;
};

char ParseDelimiter(const std::string& d) {
  if (d == "tab" || d == "\\t") return '\t';
  if (d == "space" || d == "whitespace" || d == " ") return ' ';
  if (d == "comma") return ',';
  if (d == "semicolon") return ';';
  if (d.size() == 1) return d[0];
  throw Error(ErrorKind::kUsage, "delimiter '" + d + "' is not one character",
              "use ',', ';', tab or space");
}

void ApplyColumns(IngestArgs& a) {
  ingest::ColumnMapping& m = a.options.columns;
  m.delimiter = ParseDelimiter(a.delimiter);
  m.header = !a.no_header;
  for (const std::string& spec : a.columns) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos) {
      throw Error(ErrorKind::kUsage, "--column '" + spec + "' is not FIELD=SOURCE",
                  "e.g. --column ax=acc_x, --column t=#1, --column pose=-");
    }
    const std::string field = spec.substr(0, eq), source = spec.substr(eq + 1);
    int index = -1;
    for (int f = 0; f < ingest::kNumFields; ++f) {
      if (field == ingest::FieldName(ingest::FieldAt(f))) index = f;
    }
    if (index < 0) {
      throw Error(ErrorKind::kUsage, "--column: unknown field '" + field + "'",
                  "fields: t temp_c ax ay az gx gy gz pose chamber_c");
    }
    m.source[index] = source;
  }
}

// One ingest run: its options, output path and results.
struct Run1 {
  ingest::IngestOptions options;
  std::string output;
  PlateausArtifact artifact;
  ingest::IngestStageSummary summary;
};

// `path` with "_<suffix>" before its extension: plateaus.json ->
// plateaus_2424842.json.
std::string Suffixed(const std::string& path, const std::string& suffix) {
  const size_t slash = path.find_last_of('/');
  const size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) {
    return path + "_" + suffix;
  }
  return path.substr(0, dot) + "_" + suffix + path.substr(dot);
}

// --instance: N, or all (one run per sensor_accel instance of a ULog file or
// IMU instance of a DataFlash log, unit id and output suffixed with its
// device id).
std::vector<Run1> Runs(const IngestArgs& a, const std::vector<std::string>& logs) {
  Run1 one{a.options, a.output, {}, {}};
  if (a.instance.empty()) return {one};
  if (a.instance != "all") {
    long long n = -1;
    if (!ParseInt(a.instance, &n) || n < 0 || n > 255) {
      throw Error(ErrorKind::kUsage, "--instance '" + a.instance + "' is not 0..255 or all",
                  "e.g. --instance 1");
    }
    one.options.ulog_instance = static_cast<int>(n);
    return {one};
  }
  const bool dataflash = logs.size() == 1 && ingest::IsDataflashFile(logs[0]);
  if (logs.size() != 1 || (!dataflash && !ingest::IsUlogFile(logs[0]))) {
    throw Error(ErrorKind::kUsage, "--instance all needs one PX4 ULog or ArduPilot DataFlash file");
  }
  const bool skip = a.options.bad_rows == ingest::BadLines::kSkip;
  // (instance, its suffix: the device id, else "imu<instance>")
  std::vector<std::pair<int, std::string>> instances;
  if (dataflash) {
    ingest::DataflashReaderOptions d;
    d.stop_at_damage = skip;
    for (const ingest::DataflashInstance& in : ingest::ScanDataflash(logs[0], d).instances) {
      instances.emplace_back(in.instance, in.accel_id ? std::to_string(in.accel_id)
                                                      : "imu" + std::to_string(in.instance));
    }
  } else {
    ingest::UlogReaderOptions uo;
    uo.stop_at_damage = skip;
    for (const ingest::UlogInstance& in : ingest::ScanUlog(logs[0], uo).instances) {
      if (in.topic == ingest::UlogTopic::kAccel) {
        instances.emplace_back(in.multi_id, std::to_string(in.device_id));
      }
    }
  }
  std::vector<Run1> runs;
  for (const auto& [instance, id] : instances) {
    Run1 r = one;
    r.options.ulog_instance = instance;
    r.options.unit_id = (a.options.unit_id.empty() ? std::filesystem::path(logs[0]).stem().string()
                                                  : a.options.unit_id) + "_" + id;
    r.output = Suffixed(a.output, id);
    runs.push_back(std::move(r));
  }
  if (runs.empty()) {
    throw Error(ErrorKind::kInput,
                dataflash ? "--instance all: the DataFlash log has no IMU messages"
                          : "--instance all: the ULog file has no sensor_accel instance",
                "", SourceLocation{logs[0], 0, 0});
  }
  return runs;
}

void Run(IngestArgs& a) {
  ingest::IngestOptions& o = a.options;
  std::vector<std::string> logs = a.logs;
  if (!a.accel_file.empty() || !a.gyro_file.empty()) {
    if (a.accel_file.empty() || a.gyro_file.empty() || !logs.empty()) {
      throw Error(ErrorKind::kUsage, "--accel and --gyro go together and replace LOG...",
                  "chambercal ingest --layout imu_tk --accel acc.txt --gyro gyro.txt -o out.json");
    }
    a.layout = "imu_tk";
    logs = {a.accel_file, a.gyro_file};
  } else if (a.layout == "imu_tk") {
    throw Error(ErrorKind::kUsage, "layout imu_tk needs --accel FILE --gyro FILE");
  }
  if (logs.empty()) throw Error(ErrorKind::kUsage, "no log given", "pass LOG... or --accel/--gyro");
  // (CLI11 checked both names.)
  ingest::ParseLayout(a.layout, &o.layout);
  ingest::ParseDetectStatic(a.detect_static, &o.detect_static);
  ingest::ParseBadLines(a.bad_rows, &o.bad_rows);
  ApplyColumns(a);
  if (a.no_saturation_check) o.check_saturation = false;
  if (a.no_pose_check) o.check_pose_labels = false;
  if (a.no_clip_detect) o.detect_clipping = false;
  if (a.no_motion) o.keep_motion = false;
  o.block_bytes = static_cast<size_t>(a.block_mib * (1 << 20));
  if (o.profiles_dir.empty()) o.profiles_dir = DefaultProfilesDir();

  const bool tty = StderrIsTerminal();
  bool progress_shown = false;
  if (tty) {
    o.progress = [&progress_shown](const ingest::IngestProgress& p) {
      const double pct = p.bytes_total > 0 ? 100.0 * static_cast<double>(p.bytes_done) /
                                                 static_cast<double>(p.bytes_total)
                                           : 0;
      std::fprintf(stderr,
                   "\ringest: pass %d/%d file %d/%d %5.1f%%  %.1fM rows  %.0f MB/s  ETA %.0f s   ",
                   p.pass, p.passes, p.file_index + 1, p.file_count, pct,
                   static_cast<double>(p.rows) / 1e6, p.mb_per_s, p.eta_s);
      std::fflush(stderr);
      progress_shown = true;
    };
  }
  // One run per ULog instance with --instance all, else one.
  std::vector<Run1> runs = Runs(a, logs);
  try {
    for (Run1& r : runs) r.artifact = ingest::Ingest(r.options, logs, a.plan, &r.summary);
  } catch (...) {
    if (progress_shown) std::fputs("\r\033[K", stderr);
    throw;
  }
  if (progress_shown) std::fputs("\r\033[K", stderr);
  for (const Run1& r : runs) WritePlateaus(r.artifact, r.output);
  for (const Run1& r : runs) {
    if (runs.size() > 1) PrintSummary("ingest: " + r.output + " (unit " + r.artifact.unit_id + ")");
    for (const std::string& w : r.summary.warnings) PrintSummary("ingest: warning: " + w);
    PrintSummary(a.full_summary ? r.summary.FullReport() : r.summary.BriefReport());
  }
}

// Layout, column mapping, units and identity.
void AddInputOptions(CLI::App* cmd, IngestArgs& a) {
  ingest::IngestOptions& o = a.options;
  // Layout.
  cmd->add_option("--layout", a.layout, "input layout: chambercal (default) or imu_tk")
      ->check(CLI::IsMember({"chambercal", "imu_tk"}));
  cmd->add_option("--accel", a.accel_file, "imu_tk layout: accelerometer file (t x y z)");
  cmd->add_option("--gyro", a.gyro_file, "imu_tk layout: gyroscope file (t x y z)");
  cmd->add_option("--instance", a.instance,
                  "PX4 ULog (detected by its magic bytes): the IMU instance N (sensor_accel "
                  "multi_id and its sensor_gyro); ArduPilot DataFlash (detected by its first "
                  "message): the IMU message's I; or all: one artifact per instance, unit id and "
                  "output file suffixed with its device id (-o plateaus.json -> "
                  "plateaus_<device id>.json); default the only one");
  cmd->add_option("--device-id", o.ulog_device_id,
                  "PX4 ULog: the IMU instance with this sensor_accel device_id; DataFlash: with "
                  "this INS_ACC*_ID");
  cmd->add_option("--merge-tolerance-s", o.merge_tolerance_s,
                  "imu_tk and ULog: max timestamp difference of merged rows [s]")
      ->capture_default_str();
  cmd->add_option(
      "--column", a.columns,
      "column mapping FIELD=SOURCE (repeatable): SOURCE is a header name, #N "
      "(1-based index) or - (absent); fields t temp_c ax ay az gx gy gz pose chamber_c");
  cmd->add_option("--delimiter", a.delimiter, "field delimiter: ',', ';', tab or space")
      ->capture_default_str();
  cmd->add_flag("--no-header", a.no_header, "the log has no header row (columns as #N)");
  cmd->add_option("--time-scale", o.columns.time_scale,
                  "factor from the time column's unit to seconds (0.001 for ms)")
      ->capture_default_str();
  cmd->add_option("--rate-hz", o.rate_hz,
                  "sample rate [Hz]; with --column t=- the time is row/rate "
                  "(default: metadata rate_hz, else estimated)");

  // Units and identity.
  cmd->add_option("--unit-id", o.unit_id, "unit id (default: metadata 'unit', else file stem)");
  cmd->add_option("--profile", o.profile,
                  "sensor profile name or JSON path (default: metadata 'sensor')");
  cmd->add_option("--profiles-dir", o.profiles_dir, "folder of sensor profiles");
  cmd->add_option("--accel-unit", o.accel_unit,
                  "accelerometer output unit (counts, m/s^2, g, mg; default metadata or counts)");
  cmd->add_option("--gyro-unit", o.gyro_unit,
                  "gyroscope output unit (counts, rad/s, deg/s; default metadata or counts)");
  cmd->add_option("--temp-unit", o.temp_unit,
                  "temp_c column unit: c, or counts (raw register, profile conversion)");
}

// Site and row checks.
void AddCheckOptions(CLI::App* cmd, IngestArgs& a) {
  ingest::IngestOptions& o = a.options;
  // Site.
  cmd->add_option("--gravity", o.gravity_mps2, "local gravity [m/s^2]");
  cmd->add_option("--latitude-deg", a.latitude_deg, "site latitude [deg] for WGS84 normal gravity")
      ->each([options = &o](const std::string&) { options->has_latitude = true; });
  cmd->add_option("--height-m", o.height_m, "site ellipsoidal height [m]")->capture_default_str();

  // Row checks.
  cmd->add_option("--max-gap-periods", o.max_gap_periods,
                  "a time step above this many sample periods is a gap")
      ->capture_default_str();
  cmd->add_option("--temp-step-c", o.max_temp_step_c,
                  "temperature jump [deg C] beyond which a row is a glitch")
      ->capture_default_str();
  cmd->add_option("--temp-min-c", o.temp_min_c, "lowest plausible temperature [deg C]")
      ->capture_default_str();
  cmd->add_option("--temp-max-c", o.temp_max_c, "highest plausible temperature [deg C]")
      ->capture_default_str();
  cmd->add_flag("--no-saturation-check", a.no_saturation_check,
                "keep rows at the profile's output limits");
  cmd->add_flag("--no-pose-check", a.no_pose_check,
                "keep pose runs whose means do not match their plan pose under the profile's "
                "nominal calibration (default: checked when a sensor profile is known)");
  cmd->add_option("--pose-check-margin", o.pose_check_margin,
                  "pose-label check: allowed difference = margin x the profile's sensitivity, "
                  "offset and misalignment spreads (+ lever arm, + noise)")
      ->capture_default_str();
  cmd->add_option("--pose-check-lever-arm-m", o.pose_check_lever_arm_m,
                  "pose-label check: largest distance of the IMU from the rate-table axis [m]")
      ->capture_default_str();
  cmd->add_flag("--no-clip-detect", a.no_clip_detect,
                "keep pose runs with an axis sitting at the extreme of the log's range "
                "(default: left out as clipped)");
  cmd->add_option("--clip-min-s", o.clip_min_s,
                  "clip detection: shortest stretch of samples at the extreme [s]")
      ->capture_default_str();
  cmd->add_option("--min-run-s", o.min_run_s, "shortest settled run kept [s]")
      ->capture_default_str();
  cmd->add_option("--settle-s", o.settle_s, "rows rejected at the start of every run [s]")
      ->capture_default_str();
  cmd->add_option("--bad-rows", a.bad_rows,
                  "a bad data line (too few/many fields, a field that is not a finite number, a "
                  "bad pose id, binary data): fail = an error naming it; skip = left out, "
                  "counted and the first 10 listed in the summary and plateaus.json (a last line "
                  "cut short by the end of the file is dropped with a warning in both modes)")
      ->check(CLI::IsMember({"fail", "skip"}))
      ->capture_default_str();
  cmd->add_option("--max-bad-rows", o.max_bad_rows,
                  "--bad-rows skip: more bad lines than this over all logs is an error")
      ->capture_default_str();
}

// Plateaus and the static-interval detector.
void AddSegmentationOptions(CLI::App* cmd, IngestArgs& a) {
  ingest::IngestOptions& o = a.options;
  // Segmentation.
  cmd->add_option("--plateau-max-rate", o.plateau.max_rate_c_per_min,
                  "plateau: |dT/dt| below this [deg C/min]")
      ->capture_default_str();
  cmd->add_option("--plateau-min-s", o.plateau.min_duration_s,
                  "plateau: stable for at least this long [s]")
      ->capture_default_str();
  cmd->add_option("--plateau-window-s", o.plateau.slope_window_s,
                  "plateau: dT/dt line-fit window [s]")
      ->capture_default_str();
  cmd->add_option("--plateau-merge-c", o.plateau.merge_tolerance_c,
                  "plateau: merge neighbours closer than this [deg C]")
      ->capture_default_str();
  cmd->add_option("--ramp-bin-c", o.plateau.ramp_bin_c,
                  "continuous-ramp mode: temperature bin width [deg C] (0 = plateau mode)")
      ->capture_default_str();
  cmd->add_option("--ramp-origin-c", o.plateau.ramp_origin_c, "ramp bins start here [deg C]")
      ->capture_default_str();
  cmd->add_flag("--ramp-split-runs", o.plateau.ramp_split_runs,
                "continuous-ramp mode: a settled run that crosses a bin edge (by a quarter bin) "
                "is cut there, so that a log held still through the whole ramp (a PX4 or "
                "ArduPilot thermal-calibration log) gives one plateau per bin; for `fit --mode "
                "offsets`");
  cmd->add_option("--detect-static", a.detect_static,
                  "static-interval detector: auto (when no pose column), on, off")
      ->check(CLI::IsMember({"auto", "on", "off"}))
      ->capture_default_str();
  cmd->add_option("--static-window-s", o.detector.window_s, "detector: variance window [s]")
      ->capture_default_str();
  cmd->add_option("--static-threshold-factor", o.detector.threshold_factor,
                  "detector: threshold = factor x noise floor")
      ->capture_default_str();
  cmd->add_option("--static-floor-quantile", o.detector.floor_quantile,
                  "detector: noise floor = this quantile of the moving variance")
      ->capture_default_str();
  cmd->add_option("--static-threshold", o.detector.threshold,
                  "detector: fixed threshold [units^2] instead of the automatic one");
  cmd->add_option("--static-min-s", o.detector.min_duration_s,
                  "detector: shortest static interval [s]")
      ->capture_default_str();
  cmd->add_option("--static-max-rate-dps", o.max_static_rate_dps,
                  "detector: an interval turning faster than this from the resting level (a "
                  "rate-table spin) is motion, not static [deg/s]; 0: not checked")
      ->capture_default_str();
  cmd->add_option("--match-angle-deg", o.max_match_angle_deg,
                  "detector: match intervals to plan poses within this angle [deg]")
      ->capture_default_str();
  cmd->add_flag("--no-motion", a.no_motion,
                "detector: do not keep the gyroscope samples between static intervals");
}

}  // namespace

void AddIngestCommand(CLI::App& app) {
  auto args = std::make_shared<IngestArgs>();
  ingest::IngestOptions& o = args->options;
  CLI::App* cmd = app.add_subcommand(
      "ingest",
      "Read chamber logs, find temperature plateaus and settled poses, write plateaus.json");
  cmd->footer(
      "Logs: chambercal log v1 CSV (plain or gzip), several files of one sweep in time order,\n"
      "or one PX4 ULog file (.ulg, detected by its magic bytes; see --instance),\n"
      "or one ArduPilot DataFlash log (.bin, detected by its first message; see --instance).\n"
      "Without a pose column, static intervals are detected (reference-free).\n"
      "Sensor profiles are looked up in --profiles-dir, default $CHAMBERCAL_PROFILES_DIR,\n"
      "<exe>/../share/chambercal/profiles, or the source tree's datasets/profiles.");
  cmd->add_option("logs", args->logs, "log files (CSV, optionally gzip-compressed), in time order");
  cmd->add_option("-o,--output", args->output, "output plateaus artifact (JSON)")->required();
  cmd->add_option("--plan", args->plan, "pose plan CSV (pose,up_x,up_y,up_z,rate_x_dps,...)");

  AddInputOptions(cmd, *args);
  AddCheckOptions(cmd, *args);
  AddSegmentationOptions(cmd, *args);

  // Reading.
  cmd->add_option("--threads", o.threads,
                  "parse threads, the main one included (plain files: they also read; gzip: plus "
                  "one that reads; 0 = one per core, at most 4; 1 = everything on the main "
                  "thread); the output does not depend on it")
      ->capture_default_str();
  cmd->add_option("--block-mib", args->block_mib, "read block size [MiB]")->capture_default_str();
  cmd->add_flag("--full-summary", args->full_summary, "print the full summary instead of one line");

  cmd->callback([args] {
    args->options.latitude_deg = args->latitude_deg;
    Run(*args);
  });
}

}  // namespace chambercal::app
