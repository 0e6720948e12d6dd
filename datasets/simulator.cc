#include "datasets/simulator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <numbers>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text_util.h"
#include "datasets/dataflash_writer.h"
#include "datasets/log_writer.h"
#include "datasets/random.h"
#include "datasets/ulog_writer.h"

namespace chambercal {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
// Random-stream ids (SimMixSeed); stream 1 is the unit's truth (unit_model.cc).
constexpr uint64_t kLogNoiseStream = 2;
constexpr uint64_t kPoseStatsStream = 3;

// The command-line flag of an options field (see app/simulate_command.cc).
std::string FlagOf(const std::string& field) {
  if (field == "setpoints_c") return "--plateaus";
  if (field == "gravity_mps2") return "--gravity";
  if (field == "g_sensitivity") return "--g-sensitivity-dps-per-g";
  if (field == "quadratic_scale") return "--accel-quadratic-scale/--gyro-quadratic-scale";
  std::string flag = "--" + field;
  for (char& c : flag) c = c == '_' ? '-' : c;
  return flag;
}

void Require(bool ok, const std::string& field, const std::string& what) {
  if (!ok) {
    throw Error(ErrorKind::kUsage, field + " " + what, "give " + FlagOf(field) + " a valid value");
  }
}

void CheckOptions(const SimulateOptions& o) {
  Require(std::isfinite(o.rate_hz) && o.rate_hz > 0 && o.rate_hz <= 1e6, "rate_hz",
          "must be in (0, 1e6] Hz");
  Require(o.unit_id.find_first_of("\r\n") == std::string::npos, "unit", "must be one line");
  Require(std::isfinite(o.gravity_mps2) && o.gravity_mps2 > 0, "gravity_mps2", "must be > 0");
  Require(std::isfinite(o.noise_interval_s) && o.noise_interval_s >= 0, "noise_interval_s",
          "must be >= 0");
  Require(std::isfinite(o.tail_s) && o.tail_s >= 0, "tail_s", "must be >= 0");
  Require(std::isfinite(o.dwell_after_s) && o.dwell_after_s >= 0, "dwell_after_s", "must be >= 0");
  Require(std::isfinite(o.rate_table_dps), "rate_table_dps", "must be finite");
  const FixtureOptions& f = o.fixture;
  Require(std::isfinite(f.hold_s) && f.hold_s > 0, "hold_s", "must be > 0");
  Require(std::isfinite(f.move_rate_dps) && f.move_rate_dps > 0, "move_rate_dps", "must be > 0");
  Require(std::isfinite(f.min_move_s) && f.min_move_s > 0, "min_move_s", "must be > 0");
  Require(std::isfinite(f.spin_s) && f.spin_s > 0, "spin_s", "must be > 0");
  Require(std::isfinite(f.settle_s) && f.settle_s >= 0, "settle_s", "must be >= 0");
  Require(std::isfinite(o.temp_noise_c) && o.temp_noise_c >= 0, "temp_noise_c", "must be >= 0");
  Require(o.temp_decimals <= 9, "temp_decimals", "must be <= 9");
  Require(o.chamber_decimals <= 9, "chamber_decimals", "must be <= 9");
  Require(!o.gzip || (o.gzip_level >= 1 && o.gzip_level <= 9), "gzip_level", "must be 1..9");
  if (o.format != LogFormat::kCsv) {
    const std::string name = o.format == LogFormat::kUlog ? "ulog" : "dataflash";
    Require(o.si_units, "format", name + " needs SI outputs (--si): the log holds m/s^2 and rad/s");
    Require(!o.pose_column && !o.chamber_column && !o.gzip, "format",
            name +
                " has no pose nor chamber_c field and is not gzipped: add --no-pose-column "
                "--no-chamber-column");
  }
  Require(o.dataflash_instance >= 0 && o.dataflash_instance <= 2, "dataflash_instance",
          "must be 0..2");
  Require(o.lever_arm_m.allFinite(), "lever_arm_m", "must be finite");
  Require(o.g_sensitivity.allFinite(), "g_sensitivity", "must be finite");
  Require(std::isfinite(o.accel_clip_counts) && o.accel_clip_counts >= 0, "accel_clip_counts",
          "must be >= 0");
  Require(std::isfinite(o.gyro_clip_counts) && o.gyro_clip_counts >= 0, "gyro_clip_counts",
          "must be >= 0");
  Require(o.quadratic_scale[0].allFinite() && o.quadratic_scale[1].allFinite(), "quadratic_scale",
          "must be finite");
  CheckChamberOptions(o.chamber);
}

// v rounded to `decimals` decimals (scale = 10^decimals); decimals < 0: v.
double RoundDecimals(double v, int decimals, double scale) {
  if (decimals < 0) return v;
  return static_cast<double>(std::llround(v * scale)) / scale;
}

// The analog model's linear part and offset of both sensors at one temperature.
struct Linear {
  std::array<Eigen::Matrix3d, 2> M;
  std::array<Eigen::Vector3d, 2> b;
};

// K inv(T) and b of both sensors at one temperature, from the cubics (the
// same values as truth.Evaluate(s, temp_c).M() and .b, written out because it
// runs once per sample).
Linear EvaluateAt(const TruthArtifact& truth, double temp_c) {
  Linear lin;
  const double dt = temp_c - truth.t_ref_c;
  for (int s = 0; s < 2; ++s) {
    double p[kNumParams];
    for (int i = 0; i < kNumParams; ++i) {
      const auto& c = truth.coeffs[s][i];
      p[i] = c[0] + dt * (c[1] + dt * (c[2] + dt * c[3]));
    }
    const double a_xy = p[kAlphaXY], a_xz = p[kAlphaXZ], a_yx = p[kAlphaYX];
    const double a_yz = p[kAlphaYZ], a_zx = p[kAlphaZX], a_zy = p[kAlphaZY];
    // T of eq. 1 and its inverse by cofactors.
    const double t00 = 1, t01 = -a_yz, t02 = a_zy;
    const double t10 = a_xz, t11 = 1, t12 = -a_zx;
    const double t20 = -a_xy, t21 = a_yx, t22 = 1;
    const double c00 = t11 * t22 - t12 * t21, c01 = t12 * t20 - t10 * t22;
    const double c02 = t10 * t21 - t11 * t20;
    const double inv_det = 1.0 / (t00 * c00 + t01 * c01 + t02 * c02);
    Eigen::Matrix3d& M = lin.M[s];
    M(0, 0) = c00;
    M(0, 1) = t02 * t21 - t01 * t22;
    M(0, 2) = t01 * t12 - t02 * t11;
    M(1, 0) = c01;
    M(1, 1) = t00 * t22 - t02 * t20;
    M(1, 2) = t02 * t10 - t00 * t12;
    M(2, 0) = c02;
    M(2, 1) = t01 * t20 - t00 * t21;
    M(2, 2) = t00 * t11 - t01 * t10;
    for (int r = 0; r < 3; ++r) M.row(r) *= p[kKx + r] * inv_det;
    lin.b[s] = Eigen::Vector3d(p[kBx], p[kBy], p[kBz]);
  }
  return lin;
}

// Round half away from zero, as std::round, without the library call: exact
// for |x| < 2^52 (truncation and the difference are exact there).
inline double RoundHalfAway(double x) {
  if (!(std::abs(x) < 0x1p52)) return x;  // already integral (or NaN)
  double r = static_cast<double>(static_cast<long long>(x));
  const double d = x - r;
  if (d >= 0.5) {
    r += 1;
  } else if (d <= -0.5) {
    r -= 1;
  }
  return r;
}

// One output sample of one sensor: stage(u + quad .* u.^2 + b + sigma .* z),
// u = M s_true (quad = q / FS, see SimulateOptions::quadratic_scale). The
// three axes draw their normals in x, y, z order.
inline Eigen::Vector3d MeasureSample(const Eigen::Matrix3d& M, const Eigen::Vector3d& b,
                                     const Eigen::Vector3d& sigma, const Eigen::Vector3d& s_true,
                                     const Eigen::Vector3d& quad, bool round_to_integer, double lo,
                                     double hi, SimRng* rng, long long* saturated) {
  const Eigen::Vector3d u = M * s_true;
  Eigen::Vector3d v = u + b;
  for (int a = 0; a < 3; ++a) {
    if (quad[a] != 0) v[a] += quad[a] * u[a] * u[a];
    double x = v[a] + sigma[a] * rng->Normal();
    if (round_to_integer) x = RoundHalfAway(x);
    if (x < lo) {
      x = lo;
      ++*saturated;
    } else if (x > hi) {
      x = hi;
      ++*saturated;
    }
    v[a] = x;
  }
  return v;
}

// The output stage with the options' clipping levels (inside the register
// range) and the quadratic terms as q / FS per sensor and axis.
OutputStage ClippedStage(const SimulateOptions& o, bool si, std::array<Eigen::Vector3d, 2>* quad) {
  OutputStage stage = MakeOutputStage(o.chip, si);
  const std::array<double, 2> clip{o.accel_clip_counts, o.gyro_clip_counts};
  for (int s = 0; s < 2; ++s) {
    const double scale = si ? 1.0 / o.chip.sensor[s].nominal_counts_per_si : 1.0;
    (*quad)[s] = o.quadratic_scale[s] / stage.max_output[s];
    if (clip[s] <= 0) continue;
    stage.min_output[s] = std::max(stage.min_output[s], -clip[s] * scale);
    stage.max_output[s] = std::min(stage.max_output[s], clip[s] * scale);
  }
  return stage;
}

// The sensors' inputs at a fixture state: specific force (gravity and the
// lever arm's centripetal term) and the gyroscope's rate plus K_g f.
std::array<Eigen::Vector3d, 2> SensorInputs(const SimulateOptions& o, double g,
                                            const FixtureState& motion) {
  std::array<Eigen::Vector3d, 2> in{g * motion.up, motion.omega};
  if (!o.lever_arm_m.isZero()) in[0] += motion.omega.cross(motion.omega.cross(o.lever_arm_m));
  if (!o.g_sensitivity.isZero()) in[1] += o.g_sensitivity * in[0];
  return in;
}

const PosePlan& PlanOf(const SimulateOptions& options, PosePlan* storage) {
  if (options.plan) return *options.plan;
  *storage = DefaultPosePlan(options.rate_table_dps);
  return *storage;
}

std::string MegaBytes(long long bytes) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.1f MB", static_cast<double>(bytes) / 1e6);
  return buf;
}

}  // namespace

std::string SimulateSummary::BriefReport() const {
  std::ostringstream os;
  os << "simulate: unit " << unit_id << " (seed " << seed << "), " << plateaus.size()
     << " plateaus, " << rows << " rows (" << FormatDouble(std::round(duration_s * 10) / 10)
     << " s at " << FormatDouble(rate_hz) << " Hz)";
  if (!files.empty()) {
    os << ", log " << MegaBytes(log_file_bytes);
    if (log_file_bytes != log_text_bytes) os << " (" << MegaBytes(log_text_bytes) << " text)";
  }
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", elapsed_s);
  os << ", " << buf << " s";
  if (saturated_samples[0] + saturated_samples[1] > 0) {
    os << ", saturated samples accel " << saturated_samples[0] << " gyro " << saturated_samples[1];
  }
  if (!warnings.empty()) {
    os << ", " << warnings.size() << " warning" << (warnings.size() > 1 ? "s" : "") << ": "
       << warnings.front();
  }
  return os.str();
}

TruthArtifact UnitTruth(const SimulateOptions& options) {
  TruthArtifact truth;
  if (options.truth) {
    truth = *options.truth;
    truth.rate_hz = options.rate_hz;
    truth.gravity_mps2 = options.gravity_mps2;
  } else {
    truth = DrawTruth(options.chip, options.seed, options.si_units, options.gravity_mps2,
                      options.rate_hz);
  }
  truth.plateaus.clear();
  return truth;
}

SimulateSummary SimulateRows(const SimulateOptions& options, TruthArtifact* truth_out,
                             const std::function<void(const SimRow&)>& sink) {
  const auto wall_start = std::chrono::steady_clock::now();
  CheckOptions(options);
  TruthArtifact truth = UnitTruth(options);
  PosePlan plan_storage;
  const PosePlan& plan = PlanOf(options, &plan_storage);
  const double rate = options.rate_hz;
  const Eigen::Vector3d home_up = Eigen::Vector3d::UnitZ();
  const std::vector<FixtureSegment> tumble = BuildTumble(plan, options.fixture, rate, home_up);
  std::array<Eigen::Vector3d, 2> quad;
  const OutputStage stage = ClippedStage(options, TruthIsSi(truth), &quad);
  std::array<Eigen::Vector3d, 2> sigma;
  for (Sensor s : kSensors) sigma[static_cast<int>(s)] = NoiseSigmaPerSample(truth, s, rate);
  const std::vector<double>& setpoints = options.chamber.setpoints_c;

  SimulateSummary summary;
  summary.unit_id =
      options.unit_id.empty() ? "sim-" + std::to_string(options.seed) : options.unit_id;
  summary.seed = options.seed;
  summary.rate_hz = rate;

  ChamberThermal thermal(options.chamber, rate);
  SimRng rng(options.seed, kLogNoiseStream);

  enum class Phase { kRamp, kSoak, kNoise, kTumble, kDwell, kTail, kDone };
  Phase phase = Phase::kRamp;
  size_t plateau = 0;
  thermal.SetTarget(setpoints[0]);
  SimulatedPlateau rec;
  rec.setpoint_c = setpoints[0];
  rec.t_ramp_start_s = 0;
  long long soak_start_i = 0, phase_end_i = 0;
  size_t seg = 0;
  long long seg_k = 0;
  double temp_sum = 0;
  const long long noise_samples = std::llround(options.noise_interval_s * rate);
  const long long tail_samples = std::llround(options.tail_s * rate);
  const long long dwell_samples = std::llround(options.dwell_after_s * rate);
  const double min_soak_samples = options.chamber.min_soak_s * rate;
  const double max_soak_samples = options.chamber.max_soak_s * rate;
  const double settle_c_per_s = options.chamber.settle_c_per_min / 60.0;
  const double temp_scale = std::pow(10.0, std::max(0, options.temp_decimals));

  SimRow row;
  const double g = truth.gravity_mps2;
  for (long long i = 0;; ++i) {
    const double t = static_cast<double>(i) / rate;
    // Phase changes take effect at this sample; several may happen at once
    // (e.g. no ramp, no minimum soak, no noise interval).
    for (bool changed = true; changed;) {
      changed = false;
      switch (phase) {
        case Phase::kRamp:
          if (thermal.AtTarget()) {
            phase = Phase::kSoak;
            rec.t_soak_start_s = t;
            soak_start_i = i;
            changed = true;
          }
          break;
        case Phase::kSoak: {
          const double soaked = static_cast<double>(i - soak_start_i);
          const bool quiet = std::abs(thermal.SensorRateCPerS()) < settle_c_per_s;
          if ((soaked >= min_soak_samples && quiet) || soaked >= max_soak_samples) {
            if (!quiet) {
              rec.settled = false;
              summary.warnings.push_back("plateau " + std::to_string(plateau) + " (" +
                                         FormatDouble(rec.setpoint_c) +
                                         " °C) did not settle within max_soak_s; sensor rate " +
                                         FormatDouble(thermal.SensorRateCPerS() * 60) + " °C/min");
            }
            phase = Phase::kNoise;
            rec.t_noise_start_s = t;
            phase_end_i = i + noise_samples;
            changed = true;
          }
          break;
        }
        case Phase::kNoise:
          if (i >= phase_end_i) {
            phase = Phase::kTumble;
            rec.t_tumble_start_s = t;
            seg = 0;
            seg_k = 0;
            temp_sum = 0;
            rec.temp_min_c = std::numeric_limits<double>::infinity();
            rec.temp_max_c = -std::numeric_limits<double>::infinity();
            changed = true;
          }
          break;
        case Phase::kTumble:
          if (seg == tumble.size()) {
            rec.t_tumble_end_s = t;
            rec.temp_mean_c = temp_sum / static_cast<double>(rec.pose_samples);
            phase = Phase::kDwell;
            phase_end_i = i + dwell_samples;
            changed = true;
          }
          break;
        case Phase::kDwell:
          if (i >= phase_end_i) {
            summary.plateaus.push_back(rec);
            TruthArtifact::PlateauTruth pt;
            pt.setpoint_c = rec.setpoint_c;
            pt.temp_c = rec.temp_mean_c;
            for (Sensor s : kSensors) {
              pt.params[static_cast<int>(s)] = truth.Evaluate(s, pt.temp_c).ToVector();
            }
            truth.plateaus.push_back(pt);
            ++plateau;
            if (plateau < setpoints.size()) {
              rec = SimulatedPlateau();
              rec.setpoint_c = setpoints[plateau];
              rec.t_ramp_start_s = t;
              thermal.SetTarget(rec.setpoint_c);
              phase = Phase::kRamp;
            } else {
              phase = Phase::kTail;
              phase_end_i = i + tail_samples;
            }
            changed = true;
          }
          break;
        case Phase::kTail:
          if (i >= phase_end_i) {
            phase = Phase::kDone;
            changed = true;
          }
          break;
        case Phase::kDone:
          break;
      }
    }
    if (phase == Phase::kDone) break;

    FixtureState motion;
    if (phase == Phase::kTumble) {
      motion = EvaluateSegment(tumble[seg], seg_k, rate);
      if (++seg_k == tumble[seg].samples) {
        ++seg;
        seg_k = 0;
      }
    } else {
      motion.up = home_up;
    }

    const double temp = thermal.sensor_c();
    const Linear lin = EvaluateAt(truth, temp);
    row.index = i;
    row.t_s = t;
    row.chamber_c = thermal.chamber_c();
    row.sensor_c = temp;
    row.pose = motion.label;
    row.plateau = phase == Phase::kRamp || phase == Phase::kTail ? -1 : static_cast<int>(plateau);
    const SimulateOptions::Mislabel& ml = options.mislabel;
    if (ml.plateau >= 0 && row.plateau == ml.plateau && row.pose == ml.pose) row.pose = ml.as_pose;
    row.s_true = SensorInputs(options, g, motion);
    for (int s = 0; s < 2; ++s) {
      row.out[s] = MeasureSample(lin.M[s], lin.b[s], sigma[s], row.s_true[s], quad[s],
                                 stage.round_to_integer[s], stage.min_output[s],
                                 stage.max_output[s], &rng, &summary.saturated_samples[s]);
    }
    const double reading =
        options.temp_noise_c > 0 ? temp + options.temp_noise_c * rng.Normal() : temp;
    row.temp_reading_c = RoundDecimals(reading, options.temp_decimals, temp_scale);
    if (motion.label >= 0) {
      ++rec.pose_samples;
      temp_sum += temp;
      rec.temp_min_c = std::min(rec.temp_min_c, temp);
      rec.temp_max_c = std::max(rec.temp_max_c, temp);
    }
    sink(row);
    ++summary.rows;
    summary.duration_s = t;
    if (options.progress && (summary.rows & ((1 << 20) - 1)) == 0) {
      options.progress(summary.rows, t);
    }
    thermal.Step();
  }
  if (truth_out != nullptr) *truth_out = std::move(truth);
  summary.elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return summary;
}

std::string FormatLogPreamble(const SimulateOptions& options, const TruthArtifact& truth) {
  const std::string unit =
      options.unit_id.empty() ? "sim-" + std::to_string(options.seed) : options.unit_id;
  std::string setpoints;
  for (double s : options.chamber.setpoints_c) {
    setpoints += (setpoints.empty() ? "" : ",") + FormatDouble(s);
  }
  std::string out;
  out += "# format: chambercal-log/1\n";
  out += "# unit: " + unit + "\n";
  out += "# sensor: " + options.chip.name + "\n";
  out += "# rate_hz: " + FormatDouble(options.rate_hz) + "\n";
  out += "# accel_unit: " + truth.units[0] + "\n";
  out += "# gyro_unit: " + truth.units[1] + "\n";
  out += "# gravity_mps2: " + FormatDouble(truth.gravity_mps2) + "\n";
  out += "# seed: " + std::to_string(options.seed) + "\n";
  out += "# plan: plan.csv\n";
  out += "# setpoints_c: " + setpoints + "\n";
  out += "# temp_resolution_c: " +
         (options.temp_decimals >= 0 ? FormatDouble(std::pow(10.0, -options.temp_decimals))
                                     : std::string("0")) +
         "\n";
  out += "# generator: chambercal simulate (ground truth in truth.json)\n";
  out += "t,temp_c,ax,ay,az,gx,gy,gz";
  if (options.pose_column) out += ",pose";
  if (options.chamber_column) out += ",chamber_c";
  out += "\n";
  return out;
}

namespace {

// The sweep as log v1 CSV (plain or gzip through `writer`).
SimulateSummary SimulateCsv(const SimulateOptions& options, TruthArtifact* truth,
                            LogFileWriter* writer) {
  const bool si = TruthIsSi(*truth);
  writer->Write(FormatLogPreamble(options, *truth));

  const int temp_decimals = options.temp_decimals;
  const int chamber_decimals = options.chamber_decimals;
  const bool pose_column = options.pose_column;
  const bool chamber_column = options.chamber_column;
  constexpr size_t kChunk = 1 << 20;
  constexpr size_t kMaxRow = 12 * kMaxNumberChars;
  std::vector<char> buf(kChunk + kMaxRow);
  char* const begin = buf.data();
  char* p = begin;
  auto sink = [&](const SimRow& r) {
    p = AppendShortest(p, r.t_s);
    *p++ = ',';
    p = AppendFixed(p, r.temp_reading_c, temp_decimals);
    for (int s = 0; s < 2; ++s) {
      for (int a = 0; a < 3; ++a) {
        *p++ = ',';
        p = si ? AppendShortest(p, r.out[s][a]) : AppendInt(p, static_cast<long long>(r.out[s][a]));
      }
    }
    if (pose_column) {
      *p++ = ',';
      p = AppendInt(p, r.pose);
    }
    if (chamber_column) {
      *p++ = ',';
      p = AppendFixed(p, r.chamber_c, chamber_decimals);
    }
    *p++ = '\n';
    if (static_cast<size_t>(p - begin) >= kChunk) {
      writer->Write(std::string_view(begin, static_cast<size_t>(p - begin)));
      p = begin;
    }
  };
  SimulateSummary summary = SimulateRows(options, truth, sink);
  writer->Write(std::string_view(begin, static_cast<size_t>(p - begin)));
  return summary;
}

// The sweep as a PX4 ULog file (SimulateOptions::format), written as it is
// generated in 1 MiB pieces.
void SimulateUlog(const SimulateOptions& options, TruthArtifact* truth, LogFileWriter* writer,
                  SimulateSummary* summary) {
  UlogWriter w(0);
  w.Info("char[19] sys_name", "chambercal simulate");
  w.Format(kUlogSensorAccelFormat);
  w.Format(kUlogSensorGyroFormat);
  w.AddLogged(0, 0, "sensor_accel");
  w.AddLogged(1, 0, "sensor_gyro");
  auto sink = [&](const SimRow& r) {
    UlogImuSample s[2];
    for (int k = 0; k < 2; ++k) {
      s[k].timestamp_sample_us = static_cast<uint64_t>(std::llround(r.t_s * 1e6));
      s[k].timestamp_us = s[k].timestamp_sample_us + 200;
      s[k].device_id = options.ulog_device_id;
      s[k].temperature = static_cast<float>(r.temp_reading_c);
      s[k].x = static_cast<float>(r.out[k][0]);
      s[k].y = static_cast<float>(r.out[k][1]);
      s[k].z = static_cast<float>(r.out[k][2]);
    }
    w.Data(1, UlogImuPayload(s[1]));
    w.Data(0, UlogImuPayload(s[0]));
    if (w.size() >= (1u << 20)) {
      writer->Write(w.bytes());
      w.mutable_bytes().clear();
    }
  };
  *summary = SimulateRows(options, truth, sink);
  writer->Write(w.bytes());
}

// The sweep as an ArduPilot DataFlash log (SimulateOptions::format), written
// as it is generated in 1 MiB pieces.
void SimulateDataflash(const SimulateOptions& options, TruthArtifact* truth, LogFileWriter* writer,
                       SimulateSummary* summary) {
  DataflashWriter w;
  w.Format(kDataflashParmId, "PARM", kDataflashParmFormat, kDataflashParmLabels);
  w.Format(kDataflashImuId, "IMU", kDataflashImuFormat, kDataflashImuLabels);
  const auto id = static_cast<float>(options.ulog_device_id);
  const int n = options.dataflash_instance;
  const std::string number = n == 0 ? "" : std::to_string(n + 1);  // INS_ACC_ID, INS_ACC2_ID, ...
  w.Message(kDataflashParmId, DataflashParmFields(0, "INS_ACC" + number + "_ID", id));
  w.Message(kDataflashParmId, DataflashParmFields(0, "INS_GYR" + number + "_ID", id));
  auto sink = [&](const SimRow& r) {
    DataflashImuSample s;
    s.instance = static_cast<uint8_t>(n);
    s.time_us = static_cast<uint64_t>(std::llround(r.t_s * 1e6));
    s.temp_c = static_cast<float>(r.temp_reading_c);
    for (int i = 0; i < 3; ++i) {
      s.accel[i] = static_cast<float>(r.out[0][i]);
      s.gyro[i] = static_cast<float>(r.out[1][i]);
    }
    w.Message(kDataflashImuId, DataflashImuFields(s));
    if (w.size() >= (1u << 20)) {
      writer->Write(w.bytes());
      w.mutable_bytes().clear();
    }
  };
  *summary = SimulateRows(options, truth, sink);
  writer->Write(w.bytes());
}

}  // namespace

SimulateSummary Simulate(const SimulateOptions& options, const std::string& out_dir) {
  const auto wall_start = std::chrono::steady_clock::now();
  CheckOptions(options);
  if (out_dir.empty()) throw Error(ErrorKind::kUsage, "no output folder", "pass -o OUT_DIR");
  MakeDirectories(out_dir);
  const std::filesystem::path dir(out_dir);
  const std::string log_name = options.format == LogFormat::kUlog        ? "log.ulg"
                               : options.format == LogFormat::kDataflash ? "log.bin"
                               : options.gzip                            ? "log.csv.gz"
                                                                         : "log.csv";
  const std::string log_path = (dir / log_name).string();

  TruthArtifact truth = UnitTruth(options);
  LogFileWriter writer(log_path, options.gzip ? options.gzip_level : -1);
  SimulateSummary summary;
  if (options.format == LogFormat::kUlog) {
    SimulateUlog(options, &truth, &writer, &summary);
  } else if (options.format == LogFormat::kDataflash) {
    SimulateDataflash(options, &truth, &writer, &summary);
  } else {
    summary = SimulateCsv(options, &truth, &writer);
  }
  writer.Commit();

  PosePlan plan_storage;
  const std::string plan_path = (dir / "plan.csv").string();
  const std::string truth_path = (dir / "truth.json").string();
  WriteFileAtomic(plan_path, FormatPosePlan(PlanOf(options, &plan_storage)));
  WriteTruth(truth, truth_path);

  // A log of the other compression or format left from an earlier run would
  // be a second, stale log of this unit in the folder.
  for (const char* other : {"log.csv", "log.csv.gz", "log.ulg", "log.bin"}) {
    if (log_name == other) continue;
    const std::filesystem::path stale = dir / other;
    std::error_code ec;
    if (std::filesystem::remove(stale, ec)) {
      summary.warnings.push_back("removed stale " + stale.string());
    }
  }

  summary.files = {log_path, plan_path, truth_path};
  summary.log_text_bytes = writer.text_bytes();
  summary.log_file_bytes = writer.file_bytes();
  summary.elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return summary;
}

std::vector<PoseStats> SimulatePoseStats(const TruthArtifact& truth, const PosePlan& plan,
                                         double temp_c, int samples_per_pose, uint64_t seed,
                                         const OutputStage& stage) {
  if (samples_per_pose < 1) {
    throw Error(ErrorKind::kUsage, "samples_per_pose must be >= 1");
  }
  if (!(truth.rate_hz > 0)) {
    throw Error(ErrorKind::kUsage, "truth.rate_hz must be > 0", "set the truth's sample rate");
  }
  CheckPlanForSimulation(plan);
  const Linear lin = EvaluateAt(truth, temp_c);
  std::array<Eigen::Vector3d, 2> sigma;
  for (Sensor s : kSensors)
    sigma[static_cast<int>(s)] = NoiseSigmaPerSample(truth, s, truth.rate_hz);
  SimRng rng(seed, kPoseStatsStream);
  long long saturated = 0;
  const double n = samples_per_pose;
  const double hold_s = n / truth.rate_hz;

  std::vector<PoseStats> out;
  out.reserve(plan.poses.size());
  for (size_t j = 0; j < plan.poses.size(); ++j) {
    const Pose& pose = plan.poses[j];
    const std::array<Eigen::Vector3d, 2> s_true = {truth.gravity_mps2 * pose.up,
                                                   pose.rate_dps * kDeg};
    PoseStats st;
    st.pose = pose.id;
    st.n_samples = samples_per_pose;
    st.t_start_s = static_cast<double>(j) * hold_s;
    st.t_end_s = st.t_start_s + (n - 1) / truth.rate_hz;
    st.temp_c = temp_c;
    // Sums shifted by the first sample keep the covariance accurate for
    // large offsets (and exact in integer counts).
    std::array<Eigen::Vector3d, 2> shift, sum;
    std::array<Eigen::Matrix3d, 2> sum_sq;
    for (int k = 0; k < samples_per_pose; ++k) {
      for (int s = 0; s < 2; ++s) {
        const Eigen::Vector3d v = MeasureSample(
            lin.M[s], lin.b[s], sigma[s], s_true[s], Eigen::Vector3d::Zero(),
            stage.round_to_integer[s], stage.min_output[s], stage.max_output[s], &rng, &saturated);
        if (k == 0) {
          shift[s] = v;
          sum[s].setZero();
          sum_sq[s].setZero();
        }
        const Eigen::Vector3d d = v - shift[s];
        sum[s] += d;
        sum_sq[s] += d * d.transpose();
      }
    }
    for (int s = 0; s < 2; ++s) {
      const Eigen::Vector3d mean_d = sum[s] / n;
      st.mean[s] = shift[s] + mean_d;
      st.cov[s] = n > 1 ? Eigen::Matrix3d((sum_sq[s] - n * mean_d * mean_d.transpose()) / (n - 1))
                        : Eigen::Matrix3d::Zero();
    }
    out.push_back(st);
  }
  return out;
}

std::vector<PoseStats> SimulatePoseStats(const TruthArtifact& truth, const PosePlan& plan,
                                         double temp_c, int samples_per_pose, uint64_t seed) {
  return SimulatePoseStats(truth, plan, temp_c, samples_per_pose, seed,
                           MakeOutputStage(Adxl345Itg3200(), TruthIsSi(truth)));
}

PlateausArtifact SimulatePlateaus(TruthArtifact* truth, const PosePlan& plan,
                                  const std::vector<double>& temps_c, int samples_per_pose,
                                  uint64_t seed, const std::string& unit_id) {
  PlateausArtifact a;
  a.unit_id = unit_id;
  a.sensor_profile = Adxl345Itg3200().name;
  a.metadata = {{"format", "chambercal-log/1"},
                {"unit", unit_id},
                {"sensor", a.sensor_profile},
                {"rate_hz", FormatDouble(truth->rate_hz)},
                {"accel_unit", truth->units[0]},
                {"gyro_unit", truth->units[1]},
                {"gravity_mps2", FormatDouble(truth->gravity_mps2)},
                {"seed", std::to_string(seed)}};
  a.units = truth->units;
  a.gravity_mps2 = truth->gravity_mps2;
  a.plan = plan;
  truth->plateaus.clear();
  double t0 = 0;
  long long rows = 0;
  const std::vector<PlateauDirection> directions = PlateauDirections(temps_c);
  for (size_t i = 0; i < temps_c.size(); ++i) {
    Plateau p;
    p.index = static_cast<int>(i);
    p.temp_c = p.temp_min_c = p.temp_max_c = temps_c[i];
    p.direction = directions[i];
    p.poses = SimulatePoseStats(*truth, plan, temps_c[i], samples_per_pose, SimMixSeed(seed, i));
    for (PoseStats& st : p.poses) {
      st.t_start_s += t0;
      st.t_end_s += t0;
      rows += st.n_samples;
    }
    p.t_start_s = p.poses.front().t_start_s;
    p.t_end_s = p.poses.back().t_end_s;
    t0 = p.t_end_s + 1.0 / truth->rate_hz;
    a.trace_t_s.push_back(p.t_start_s);
    a.trace_temp_c.push_back(p.temp_c);
    a.plateaus.push_back(std::move(p));

    TruthArtifact::PlateauTruth pt;
    pt.setpoint_c = temps_c[i];
    pt.temp_c = temps_c[i];
    for (Sensor s : kSensors) {
      pt.params[static_cast<int>(s)] = truth->Evaluate(s, temps_c[i]).ToVector();
    }
    truth->plateaus.push_back(pt);
  }
  a.summary.files = {"(simulated)"};
  a.summary.rows_read = rows;
  a.summary.rows_used = rows;
  a.summary.duration_s = t0;
  a.summary.rate_hz = truth->rate_hz;
  return a;
}

}  // namespace chambercal
