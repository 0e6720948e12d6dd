// `chambercal simulate`: writes a synthetic chamber sweep (log, pose plan,
// ground truth) into a folder. See datasets/simulator.h.
#include <cstdio>
#include <memory>
#include <string>

#include "app/commands.h"
#include "core/error.h"
#include "core/gravity.h"
#include "core/text_util.h"
#include "datasets/simulator.h"

namespace chambercal::app {
namespace {

std::vector<double> ParseSetpoints(const std::string& text) {
  std::vector<double> out;
  for (std::string_view field : SplitFields(text, ',')) {
    double v;
    if (!ParseDouble(field, &v)) {
      throw Error(ErrorKind::kUsage,
                  "--plateaus: '" + std::string(Trim(field)) + "' is not a temperature",
                  "give a comma list of °C, e.g. --plateaus=-40,-15,10,35,60,85");
    }
    out.push_back(v);
  }
  return out;
}

std::string JoinSetpoints(const std::vector<double>& v) {
  std::string s;
  for (double x : v) s += (s.empty() ? "" : ",") + FormatDouble(x);
  return s;
}

struct SimulateArgs {
  SimulateOptions options;
  std::string plateaus;
  std::string out_dir;
  std::string plan_path;
  double start_c = 0;
  double latitude_deg = 0, height_m = 0;
  // Effects outside the calibration model (SimulateOptions), as given.
  std::vector<double> lever_arm_m, g_sensitivity_dps_per_g, accel_quadratic, gyro_quadratic;
  std::vector<int> mislabel;
  std::string format = "csv";
};

// A 3-vector from 1 value (all axes) or 3 values.
Eigen::Vector3d AxesOf(const std::vector<double>& v, const std::string& flag) {
  if (v.size() == 1) return Eigen::Vector3d::Constant(v[0]);
  if (v.size() == 3) return Eigen::Vector3d(v[0], v[1], v[2]);
  throw Error(ErrorKind::kUsage, flag + " takes 1 or 3 values", "e.g. " + flag + " 0.03,0.02,0.01");
}

// The effects given on the command line, into the options.
void SetEffects(const SimulateArgs& a, SimulateOptions* o) {
  constexpr double kRadPerDeg = 3.14159265358979323846 / 180.0;
  if (!a.lever_arm_m.empty()) o->lever_arm_m = AxesOf(a.lever_arm_m, "--lever-arm-m");
  const std::vector<double>& k = a.g_sensitivity_dps_per_g;
  const double to_si = kRadPerDeg / kStandardGravity;  // (deg/s)/g -> (rad/s)/(m/s^2)
  if (k.size() == 9) {
    for (int i = 0; i < 9; ++i) o->g_sensitivity(i / 3, i % 3) = k[i] * to_si;
  } else if (!k.empty()) {
    o->g_sensitivity = (AxesOf(k, "--g-sensitivity-dps-per-g") * to_si).asDiagonal();
  }
  if (!a.accel_quadratic.empty()) {
    o->quadratic_scale[0] = AxesOf(a.accel_quadratic, "--accel-quadratic-scale");
  }
  if (!a.gyro_quadratic.empty()) {
    o->quadratic_scale[1] = AxesOf(a.gyro_quadratic, "--gyro-quadratic-scale");
  }
  if (!a.mislabel.empty()) {
    if (a.mislabel.size() != 3) {
      throw Error(ErrorKind::kUsage, "--mislabel takes PLATEAU,POSE,AS_POSE",
                  "e.g. --mislabel 0,5,8 writes pose 5 of the first plateau as pose 8");
    }
    o->mislabel = {a.mislabel[0], a.mislabel[1], a.mislabel[2]};
  }
}

}  // namespace

void AddSimulateCommand(CLI::App& app) {
  auto args = std::make_shared<SimulateArgs>();
  SimulateOptions& o = args->options;
  args->plateaus = JoinSetpoints(o.chamber.setpoints_c);

  CLI::App* cmd = app.add_subcommand(
      "simulate",
      "Simulate a chamber sweep of one ADXL345 + ITG-3200 unit: writes OUT_DIR/log.csv "
      "(or log.csv.gz), plan.csv and truth.json");
  cmd->footer(
      "The unit's 24 parameters are cubics in (temp_c - 25) drawn from --seed; the chamber steps "
      "through the plateaus, the sensor follows with a lag plus self-heating, and after it has "
      "settled and a static noise interval the fixture runs the 27-pose plan. Same options, same "
      "bytes. Big benchmark log (~1 GB): --rate-hz 1000 --noise-interval-s 3000.");
  cmd->add_option("-o,--output", args->out_dir, "output folder (created when missing)")->required();
  cmd->add_option("--seed", o.seed, "seed of the unit's parameters and of the noise")
      ->capture_default_str();
  cmd->add_option("--unit", o.unit_id, "unit id written in the log (default sim-<seed>)");
  cmd->add_option("--rate-hz", o.rate_hz, "sample rate [Hz]")->capture_default_str();
  cmd->add_option("--plateaus", args->plateaus,
                  "chamber setpoints in visiting order [°C], comma list; write "
                  "--plateaus=-40,... when the list starts with a minus sign")
      ->capture_default_str();
  cmd->add_option("--start-c", args->start_c,
                  "chamber and sensor temperature at power-on [°C] (default: first plateau)");
  cmd->add_option("--ramp-c-per-min", o.chamber.ramp_c_per_min, "chamber ramp rate [°C/min]")
      ->capture_default_str();
  cmd->add_option("--sensor-lag-s", o.chamber.sensor_lag_s,
                  "time constant of the sensor following the chamber air [s]")
      ->capture_default_str();
  cmd->add_option("--self-heating-c", o.chamber.self_heating_c,
                  "steady self-heating of the sensor die [°C]")
      ->capture_default_str();
  cmd->add_option("--self-heating-tau-s", o.chamber.self_heating_tau_s,
                  "time constant of the self-heating after power-on [s]")
      ->capture_default_str();
  cmd->add_option("--settle-c-per-min", o.chamber.settle_c_per_min,
                  "a plateau starts when the sensor's temperature changes slower than this "
                  "[°C/min]")
      ->capture_default_str();
  cmd->add_option("--min-soak-s", o.chamber.min_soak_s,
                  "shortest soak after the chamber reaches its setpoint [s]")
      ->capture_default_str();
  cmd->add_option("--max-soak-s", o.chamber.max_soak_s,
                  "longest soak; the plateau then starts anyway with a warning [s]")
      ->capture_default_str();
  cmd->add_option("--noise-interval-s", o.noise_interval_s,
                  "static rest at +z before each tumble, labelled -1, for noise statistics [s]")
      ->capture_default_str();
  cmd->add_option("--dwell-after-s", o.dwell_after_s,
                  "rest at +z after each tumble before the chamber moves on, labelled -1 [s]")
      ->capture_default_str();
  cmd->add_option("--tail-s", o.tail_s, "rest at the end of the log [s]")->capture_default_str();
  cmd->add_option("--hold-s", o.fixture.hold_s, "time each pose is held settled [s]")
      ->capture_default_str();
  cmd->add_option("--rate-table-dps", o.rate_table_dps,
                  "rate-table rate of the default 27-pose plan [deg/s]")
      ->capture_default_str();
  cmd->add_option("--plan", args->plan_path,
                  "pose plan CSV to run instead of the default 27-pose plan (rate poses must "
                  "turn about their up axis)");
  cmd->add_option("--move-rate-dps", o.fixture.move_rate_dps,
                  "peak angular speed of moves between poses [deg/s]")
      ->capture_default_str();
  cmd->add_option("--spin-s", o.fixture.spin_s, "rate-table spin-up / spin-down time [s]")
      ->capture_default_str();
  cmd->add_option("--settle-s", o.fixture.settle_s,
                  "settling after each move before the pose is labelled [s]")
      ->capture_default_str();
  cmd->add_option("--gravity", o.gravity_mps2, "local gravity [m/s^2]")->capture_default_str();
  cmd->add_option("--latitude-deg", args->latitude_deg,
                  "site latitude: gravity from WGS84 normal gravity (with --height-m)");
  cmd->add_option("--height-m", args->height_m, "site ellipsoidal height [m] (with --latitude-deg)")
      ->capture_default_str();
  cmd->add_option("--temp-noise-c", o.temp_noise_c,
                  "standard deviation of the temperature reading's noise [°C]")
      ->capture_default_str();
  cmd->add_option("--temp-decimals", o.temp_decimals,
                  "decimals of temp_c (reading quantum 10^-n °C; negative: full precision)")
      ->capture_default_str();
  cmd->add_flag("--si", o.si_units,
                "write SI outputs (m/s^2, rad/s; K = 1 ± errors, no rounding) instead of counts");
  cmd->add_flag("--no-pose-column{false}", o.pose_column,
                "leave out the pose column (a log for reference-free calibration)");
  cmd->add_flag("--no-chamber-column{false}", o.chamber_column, "leave out the chamber_c column");
  cmd->add_option("--lever-arm-m", args->lever_arm_m,
                  "IMU position off the rate-table axis, platform frame [m], x,y,z (adds the "
                  "centripetal acceleration of spinning poses; default 0: off)")
      ->delimiter(',');
  cmd->add_option("--g-sensitivity-dps-per-g", args->g_sensitivity_dps_per_g,
                  "gyroscope g-sensitivity [(deg/s)/g]: 1 value or x,y,z (diagonal) or 9 values "
                  "(row-major matrix); default 0: off")
      ->delimiter(',');
  cmd->add_option("--accel-clip-counts", o.accel_clip_counts,
                  "accelerometer output saturates at +-N counts (0: off, the register range only)")
      ->capture_default_str();
  cmd->add_option("--gyro-clip-counts", o.gyro_clip_counts,
                  "gyroscope output saturates at +-N counts (0: off, the register range only)")
      ->capture_default_str();
  cmd->add_option("--accel-quadratic-scale", args->accel_quadratic,
                  "accelerometer second-order scale term: error at full-scale input as a "
                  "fraction of full scale, 1 value or x,y,z (default 0: off)")
      ->delimiter(',');
  cmd->add_option("--gyro-quadratic-scale", args->gyro_quadratic,
                  "gyroscope second-order scale term, as --accel-quadratic-scale")
      ->delimiter(',');
  cmd->add_option("--mislabel", args->mislabel,
                  "PLATEAU,POSE,AS_POSE: write the hold of POSE in plateau PLATEAU (0-based) with "
                  "the label AS_POSE (default: off)")
      ->delimiter(',');
  cmd->add_flag("--gzip", o.gzip, "write log.csv.gz instead of log.csv");
  cmd->add_option("--format", args->format,
                  "log format: csv (log.csv), ulog (log.ulg, a PX4 ULog with sensor_accel and "
                  "sensor_gyro) or dataflash (log.bin, an ArduPilot DataFlash log with IMU "
                  "messages); ulog and dataflash need --si --no-pose-column --no-chamber-column")
      ->check(CLI::IsMember({"csv", "ulog", "dataflash"}))
      ->capture_default_str();
  cmd->add_option("--ulog-device-id", o.ulog_device_id,
                  "ulog: the device_id of both sensors; dataflash: INS_ACC_ID and INS_GYR_ID")
      ->capture_default_str();
  cmd->add_option("--dataflash-instance", o.dataflash_instance,
                  "dataflash: the IMU instance (I) of the messages, 0..2")
      ->check(CLI::Range(0, 2))
      ->capture_default_str();
  cmd->add_option("--gzip-level", o.gzip_level, "zlib level 1 (fast) .. 9 (small)")
      ->check(CLI::Range(1, 9))
      ->capture_default_str();

  cmd->callback([args, cmd] {
    SimulateOptions options = args->options;
    options.format = args->format == "ulog"        ? LogFormat::kUlog
                     : args->format == "dataflash" ? LogFormat::kDataflash
                                                   : LogFormat::kCsv;
    options.chamber.setpoints_c = ParseSetpoints(args->plateaus);
    SetEffects(*args, &options);
    if (cmd->count("--start-c") > 0) options.chamber.start_c = args->start_c;
    if (cmd->count("--latitude-deg") > 0) {
      if (cmd->count("--gravity") > 0) {
        throw Error(ErrorKind::kUsage, "both --gravity and --latitude-deg given",
                    "give the gravity or the site, not both");
      }
      options.gravity_mps2 = NormalGravity(args->latitude_deg, args->height_m);
    }
    if (!args->plan_path.empty()) options.plan = ReadPosePlan(args->plan_path);
    if (StderrIsTerminal()) {
      options.progress = [](long long rows, double t_s) {
        std::fprintf(stderr, "\rsimulate: %lld rows, t = %.0f s", rows, t_s);
        std::fflush(stderr);
      };
    }
    const SimulateSummary summary = Simulate(options, args->out_dir);
    if (options.progress) std::fputs("\r\033[K", stderr);
    PrintSummary(summary.BriefReport());
  });
}

}  // namespace chambercal::app
