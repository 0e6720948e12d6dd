// The first step of Ingest: options and the first log's header -> the
// resolved profile, units, gravity, saturation limits and sample rate.
#include <algorithm>
#include <cctype>
#include <cstdio>
#include <limits>

#include "core/error.h"
#include "core/gravity.h"
#include "core/text_util.h"
#include "ingest/dataflash_reader.h"
#include "ingest/ingest_internal.h"
#include "ingest/ulog_reader.h"

namespace chambercal::ingest {
namespace internal {
namespace {

void CheckOptions(const IngestOptions& o, const std::vector<std::string>& logs) {
  if (logs.empty()) throw Error(ErrorKind::kUsage, "no log given", "pass one or more log files");
  if (o.layout == Layout::kImuTk && logs.size() != 2) {
    throw Error(ErrorKind::kUsage,
                "layout imu_tk needs exactly two files (accelerometer, gyroscope), got " +
                    std::to_string(logs.size()),
                "pass --accel FILE --gyro FILE");
  }
  if (!(o.max_gap_periods > 1) || !(o.plateau.max_rate_c_per_min > 0) ||
      !(o.plateau.slope_window_s > 0) || !(o.detector.window_s > 0) || !(o.trace_bin_s > 0)) {
    throw Error(ErrorKind::kUsage, "a threshold option is not positive",
                "check --max-gap-periods (> 1), --plateau-max-rate, --plateau-window, "
                "--static-window and the trace bin");
  }
  if (o.max_bad_rows < 0) {
    throw Error(ErrorKind::kUsage, "--max-bad-rows is negative", "give a count >= 0");
  }
  if (!(o.pose_check_margin > 0) || !(o.pose_check_lever_arm_m >= 0) ||
      !(o.pose_check_sigmas >= 0) || !(o.pose_check_misalignment_deg >= 0) ||
      !(o.pose_check_misalignment_deg < 90)) {
    throw Error(ErrorKind::kUsage, "a pose-label check option is out of range",
                "--pose-check-margin > 0, --pose-check-lever-arm-m >= 0 (and sigmas >= 0, "
                "misalignment 0..90 deg)");
  }
  if (!(o.clip_min_s >= 0) || o.clip_min_samples < 1) {
    throw Error(ErrorKind::kUsage, "a clip detection option is out of range",
                "--clip-min-s >= 0 (and at least 1 sample)");
  }
  if (o.plateau.ramp_split_runs && !(o.plateau.ramp_bin_c > 0)) {
    throw Error(ErrorKind::kUsage, "--ramp-split-runs needs the continuous-ramp mode",
                "pass --ramp-bin-c W (the bin width, deg C)");
  }
}

// ---- PX4 ULog input (IngestOptions::ulog_instance)
std::string InstanceList(const std::vector<UlogInstance>& list) {
  std::string out;
  for (const UlogInstance& in : list) {
    out += std::string(out.empty() ? "" : "; ") + UlogTopicName(in.topic) + " instance " +
           std::to_string(in.multi_id) + " (" +
           (in.device_id ? "device id " + std::to_string(in.device_id) + ", " : "") +
           std::to_string(in.samples) + " samples)";
  }
  return out;
}

// One IMU instance of a binary log: its number and device id.
struct Candidate {
  int instance = 0;
  long long device_id = 0;
};

// The index in `candidates` of the instance the options choose
// (IngestOptions::ulog_instance, ulog_device_id), else an input error
// naming what the file has (`listed`). `file` and `noun` word it: "ULog
// file", "sensor_accel".
size_t ChooseInstance(const IngestOptions& o, const std::string& path,
                      const std::vector<Candidate>& candidates, const std::string& file,
                      const std::string& noun, const std::string& listed) {
  const std::string hint = "choose one with --instance N or --device-id ID, or --instance all";
  for (size_t k = 0; k < candidates.size(); ++k) {
    const Candidate& c = candidates[k];
    if (o.ulog_instance >= 0   ? c.instance == o.ulog_instance
        : o.ulog_device_id > 0 ? c.device_id == o.ulog_device_id
                               : candidates.size() == 1) {
      return k;
    }
  }
  const std::string asked = o.ulog_instance >= 0 ? "instance " + std::to_string(o.ulog_instance)
                            : o.ulog_device_id > 0
                                ? "device id " + std::to_string(o.ulog_device_id)
                                : std::string();
  ThrowInput({path, 0, 0},
             (asked.empty() ? file + " has " + std::to_string(candidates.size()) + " IMU instances"
                            : file + " has no " + noun + " " + asked) +
                 ": " + listed,
             hint);
}

// The sensor_accel instance chosen by the options.
const UlogInstance& ChooseAccel(const IngestOptions& o, const std::string& path,
                                const std::vector<const UlogInstance*>& accel,
                                const std::vector<UlogInstance>& all) {
  std::vector<Candidate> candidates;
  for (const UlogInstance* a : accel) candidates.push_back({a->multi_id, a->device_id});
  return *accel[ChooseInstance(o, path, candidates, "ULog file", "sensor_accel",
                               InstanceList(all))];
}

// The mappings of a ULog file: sensor_accel and sensor_gyro of one
// instance, merged as the imu_tk pair, else sensor_combined.
void ResolveUlog(const IngestOptions& o, const std::vector<std::string>& logs, ResolvedInputs* in) {
  if (logs.size() != 1 || o.layout != Layout::kChambercal) {
    throw Error(ErrorKind::kUsage, "a ULog file is read alone, in the default layout",
                "pass one .ulg file (its instances are chosen with --instance)");
  }
  UlogReaderOptions uo;
  uo.stop_at_damage = o.bad_rows == BadLines::kSkip;
  const UlogScan scan = ScanUlog(logs[0], uo);
  std::vector<const UlogInstance*> accel, gyro, combined;
  for (const UlogInstance& i : scan.instances) {
    (i.topic == UlogTopic::kAccel  ? accel
     : i.topic == UlogTopic::kGyro ? gyro
                                   : combined)
        .push_back(&i);
  }
  ColumnMapping m;
  in->ulog = true;
  if (accel.empty() || gyro.empty()) {
    if (combined.empty()) {
      ThrowInput({logs[0], 0, 0},
                 "ULog file has no sensor_accel and sensor_gyro samples, nor sensor_combined" +
                     (scan.instances.empty() ? std::string() : ": " + InstanceList(scan.instances)),
                 "log the sensor topics (PX4: SDLOG_PROFILE thermal calibration)");
    }
    m.ulog = {UlogTopic::kCombined, combined.front()->multi_id, true};
    in->mappings = {m};
    in->notes.push_back("ULog: no sensor_accel and sensor_gyro pair; sensor_combined read (no "
                        "temperature)");
  } else {
    const UlogInstance& a = ChooseAccel(o, logs[0], accel, scan.instances);
    const UlogInstance* g = nullptr;
    for (const UlogInstance* c : gyro) {
      if (c->device_id == a.device_id && (!g || c->multi_id == a.multi_id)) g = c;
    }
    for (const UlogInstance* c : gyro) {
      if (!g && c->multi_id == a.multi_id) g = c;
    }
    if (!g) {
      ThrowInput({logs[0], 0, 0},
                 "ULog file has no sensor_gyro for sensor_accel instance " +
                     std::to_string(a.multi_id) + ": " + InstanceList(scan.instances),
                 "choose another instance with --instance N");
    }
    in->imu_tk = true;
    in->device_ids = {a.device_id, g->device_id};
    m.ulog = {UlogTopic::kAccel, a.multi_id, true};
    ColumnMapping mg;
    mg.ulog = {UlogTopic::kGyro, g->multi_id, false};
    in->mappings = {m, mg};
    in->notes.push_back("ULog: sensor_accel instance " + std::to_string(a.multi_id) +
                        " (device id " + std::to_string(a.device_id) + ") and sensor_gyro instance " +
                        std::to_string(g->multi_id) + " (device id " +
                        std::to_string(g->device_id) + ") merged on timestamp_sample");
  }
  if (scan.dropouts > 0) {
    in->notes.push_back("ULog: " + std::to_string(scan.dropouts) + " dropouts (" +
                        std::to_string(scan.dropout_ms) + " ms lost)");
  }
  if (scan.cut_messages > 0) {
    in->notes.push_back("ULog: " + std::to_string(scan.cut_messages) +
                        " messages cut short before appended data, left out");
  }
}

// ---- ArduPilot DataFlash input (IngestOptions::ulog_instance, ulog_device_id)
std::string InstanceList(const std::vector<DataflashInstance>& list) {
  std::string out;
  for (const DataflashInstance& in : list) {
    out += std::string(out.empty() ? "" : "; ") + "IMU instance " + std::to_string(in.instance) +
           " (" + (in.accel_id ? "device id " + std::to_string(in.accel_id) + ", " : "") +
           std::to_string(in.samples) + " samples)";
  }
  return out;
}

// The mapping of a DataFlash file: one IMU instance, accelerometer and
// gyroscope in each message; the device ids from its INS_ACC*_ID /
// INS_GYR*_ID parameters.
void ResolveDataflash(const IngestOptions& o, const std::vector<std::string>& logs,
                      ResolvedInputs* in) {
  if (logs.size() != 1 || o.layout != Layout::kChambercal) {
    throw Error(ErrorKind::kUsage, "a DataFlash log is read alone, in the default layout",
                "pass one .bin file (its instances are chosen with --instance)");
  }
  DataflashReaderOptions d;
  d.stop_at_damage = o.bad_rows == BadLines::kSkip;
  const DataflashScan scan = ScanDataflash(logs[0], d);
  if (scan.instances.empty()) {
    if (scan.damage) throw *scan.damage;
    ThrowInput({logs[0], 0, 0}, "DataFlash log has no IMU messages",
               "log the IMU messages (ArduPilot: LOG_BITMASK with IMU)");
  }
  std::vector<Candidate> candidates;
  for (const DataflashInstance& i : scan.instances) candidates.push_back({i.instance, i.accel_id});
  const DataflashInstance& chosen = scan.instances[ChooseInstance(
      o, logs[0], candidates, "DataFlash log", "IMU", InstanceList(scan.instances))];
  ColumnMapping m;
  m.dataflash_imu = chosen.instance;
  in->mappings = {m};
  in->device_ids = {chosen.accel_id, chosen.gyro_id};
  in->imu_instance = chosen.instance;
  in->notes.push_back("DataFlash: IMU instance " + std::to_string(chosen.instance) +
                      (chosen.accel_id || chosen.gyro_id
                           ? " (device ids " + std::to_string(chosen.accel_id) + ", " +
                                 std::to_string(chosen.gyro_id) + ")"
                           : std::string(" (no INS_ACC*_ID / INS_GYR*_ID parameters)")));
}

// The rate of the first 2000 time steps' median step [Hz], 0 without two
// distinct times.
double MedianRate(const std::string& path, LogReaderOptions ro) {
  ro.threads = 1;
  LogReader reader(path, ro);
  std::vector<double> t;
  while (t.size() < 2001) {
    const RowBatch* b = reader.Next();
    if (b == nullptr) break;
    for (const LogRow& r : b->rows) {
      t.push_back(r.t);
      if (t.size() >= 2001) break;
    }
  }
  std::vector<double> dt;
  for (size_t i = 1; i < t.size(); ++i) {
    if (t[i] > t[i - 1]) dt.push_back(t[i] - t[i - 1]);
  }
  if (dt.empty()) return 0;
  std::nth_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(dt.size() / 2), dt.end());
  return 1.0 / dt[dt.size() / 2];
}

double MetaNumber(const LogHeader& h, const char* key) {
  const std::string* v = Meta(h.metadata, key);
  if (v == nullptr) return 0;
  double x = 0;
  if (!ParseDouble(*v, &x) || !(x > 0)) {
    ThrowInput({h.path, 0, 0},
               std::string("metadata '") + key + "' is '" + *v + "', expected a positive number",
               std::string("fix the '# ") + key + ": ...' line");
  }
  return x;
}

// Which columns the log has and whether the static detector finds the runs.
void ResolveColumns(const IngestOptions& o, ResolvedInputs* in) {
  Resolved& r = in->r;
  const LogHeader& first = in->first;
  r.has_pose = !in->imu_tk && first.Has(Field::kPose);
  r.has_temp = (!in->imu_tk || in->ulog) && first.Has(Field::kTempC);
  r.has_chamber = !in->imu_tk && first.Has(Field::kChamberC);
  switch (o.detect_static) {
    case DetectStatic::kOn:
      r.detector = true;
      if (r.has_pose) in->notes.push_back("pose column ignored: static intervals detected instead");
      r.has_pose = false;
      break;
    case DetectStatic::kOff:
      if (!r.has_pose) {
        throw Error(ErrorKind::kUsage, "the log has no pose column and static detection is off",
                    "turn static detection on (auto) for a log without pose ids");
      }
      break;
    case DetectStatic::kAuto:
      r.detector = !r.has_pose;
      break;
  }
}

void ResolveProfile(const IngestOptions& o, ResolvedInputs* in) {
  std::string name = o.profile;
  if (name.empty()) {
    if (const std::string* v = Meta(in->first.metadata, "sensor")) name = *v;
  }
  if (name.empty()) return;
  // The log's '# sensor:' line names a profile of the profiles folder; a path
  // there would make the log choose which file ingest opens.
  if (o.profile.empty() && name.find('/') != std::string::npos) {
    ThrowInput({in->first.path, 0, 0},
               "metadata 'sensor': '" + name + "' is not a profile name (it contains '/')",
               "name a profile of the profiles folder, or give a profile file with --profile");
  }
  const std::string dir = o.profiles_dir.empty() ? DefaultProfilesDir() : o.profiles_dir;
  try {
    in->r.profile = LoadProfile(name, dir);
  } catch (const Error& e) {
    // A profile named by the log's '# sensor:' line: the error is in the log.
    if (!o.profile.empty() || e.kind() != ErrorKind::kInput || !e.where().file.empty()) throw;
    ThrowInput({in->first.path, 0, 0}, "metadata 'sensor': " + e.message(), e.hint());
  }
}

// Output units of both sensors and the temperature's (raw counts or deg C).
void ResolveUnits(const IngestOptions& o, ResolvedInputs* in) {
  Resolved& r = in->r;
  const auto& meta = in->first.metadata;
  const std::string* mu_a = Meta(meta, "accel_unit");
  const std::string* mu_g = Meta(meta, "gyro_unit");
  r.units[0] = NormUnit(!o.accel_unit.empty() ? o.accel_unit : mu_a ? *mu_a : "counts");
  r.units[1] = NormUnit(!o.gyro_unit.empty() ? o.gyro_unit : mu_g ? *mu_g : "counts");
  std::string temp_unit = o.temp_unit;
  if (temp_unit.empty()) {
    if (const std::string* v = Meta(meta, "temp_unit")) temp_unit = *v;
  }
  temp_unit = NormUnit(temp_unit);
  if (temp_unit == "counts") {
    if (!r.profile || !r.profile->temperature.available) {
      ThrowInput({in->first.path, 0, 0},
                 "temperature is in raw counts but " +
                     (r.profile ? "profile '" + r.profile->name + "' has no temperature conversion"
                                : std::string("no sensor profile is given")),
                 "name the sensor profile (--profile or '# sensor:') or log temp_c in deg C");
    }
    r.temp_raw = true;
  } else if (!temp_unit.empty() && temp_unit != "c" && temp_unit != "degc" &&
             temp_unit != "celsius" && temp_unit != "deg c") {
    ThrowInput({in->first.path, 0, 0}, "unknown temperature unit '" + temp_unit + "'",
               "use temp_unit c (degrees Celsius) or counts (raw register)");
  }
}

void ResolveGravity(const IngestOptions& o, ResolvedInputs* in) {
  Resolved& r = in->r;
  if (o.gravity_mps2 > 0) {
    r.gravity = o.gravity_mps2;
    r.gravity_from = GravitySource::kOption;
    r.gravity_source = "option";
  } else if (o.has_latitude) {
    r.gravity = NormalGravity(o.latitude_deg, o.height_m);
    r.gravity_from = GravitySource::kLatitude;
    r.gravity_source = "WGS84 normal gravity at latitude " + FormatDouble(o.latitude_deg) +
                       " deg, height " + FormatDouble(o.height_m) + " m";
  } else if (const double g = MetaNumber(in->first, "gravity_mps2"); g > 0) {
    r.gravity = g;
    r.gravity_from = GravitySource::kMetadata;
    r.gravity_source = "log metadata";
  } else {
    r.gravity = kStandardGravity;
    r.gravity_from = GravitySource::kStandard;
    r.gravity_source = "standard gravity";
    in->notes.push_back(
        "no site given: standard gravity 9.80665 m/s^2 used (give --gravity or "
        "--latitude-deg/--height-m)");
  }
  if (!IsEarthGravity(r.gravity)) {
    const std::string message = "gravity " + FormatDouble(r.gravity) + " m/s^2 is not on Earth";
    if (r.gravity_from == GravitySource::kMetadata) {
      // Bad data in the log, not a bad option.
      ThrowInput({in->first.path, 0, 0}, "metadata 'gravity_mps2': " + message,
                 "fix the '# gravity_mps2: ...' line, or give --gravity");
    }
    throw Error(ErrorKind::kUsage, message, "give local gravity in m/s^2 (about 9.78 .. 9.83)");
  }
}

// The profile's output limits in the log's units (rows at or beyond them
// are saturated).
void ResolveSaturation(const IngestOptions& o, ResolvedInputs* in) {
  Resolved& r = in->r;
  if (!o.check_saturation) return;
  if (!r.profile) {
    in->notes.push_back("no sensor profile: saturation not checked");
    return;
  }
  r.saturation = true;
  for (int s = 0; s < 2; ++s) {
    const SensorChannelProfile& c = r.profile->sensor[s];
    double lo = c.counts_min, hi = c.counts_max;
    if (r.units[s] != "counts") {
      const double f = SiToUnit(r.units[s], s == 0, r.gravity);
      if (f > 0) {
        lo = -c.full_scale_si * f;
        hi = c.full_scale_si * f;
      } else {
        lo = -std::numeric_limits<double>::infinity();
        hi = std::numeric_limits<double>::infinity();
        in->notes.push_back(std::string("unit '") + r.units[s] + "' of the " +
                            (s == 0 ? "accelerometer" : "gyroscope") +
                            " is not known: saturation not checked");
      }
    }
    for (int i = 0; i < 3; ++i) {
      r.lo[3 * s + i] = lo;
      r.hi[3 * s + i] = hi;
    }
  }
}

// The detector's turn-rate limit in gyroscope output units: through the
// unit, or the profile's sensitivity for counts.
void ResolveTurnRate(const IngestOptions& o, ResolvedInputs* in) {
  Resolved& r = in->r;
  if (!r.detector || !(o.max_static_rate_dps > 0)) return;
  const double rad_s = o.max_static_rate_dps * kPi / 180;
  if (r.units[1] == "counts") {
    if (!r.profile) {
      in->notes.push_back(
          "gyroscope in counts without a sensor profile: static intervals are not checked for "
          "turning (a rate-table spin reads as static); give --profile");
      return;
    }
    for (int k = 0; k < 3; ++k) r.max_turn_rate[k] = rad_s * std::abs(r.profile->sensor[1].sensitivity[k]);
    return;
  }
  const double f = SiToUnit(r.units[1], false, r.gravity);
  if (!(f > 0)) {
    in->notes.push_back("unit '" + r.units[1] +
                        "' of the gyroscope is not known: static intervals are not checked for "
                        "turning");
    return;
  }
  r.max_turn_rate = {rad_s * f, rad_s * f, rad_s * f};
}

// The nominal rate: the option, the mapping's (a log without time), the
// metadata, else the median step of the first rows.
// No IMU log is sampled faster than this [Hz].
constexpr double kMaxRateHz = 1e6;

void ResolveRate(const IngestOptions& o, const std::vector<std::string>& logs, ResolvedInputs* in) {
  Resolved& r = in->r;
  const ColumnMapping& mapping = in->mappings[0];
  if (o.rate_hz > 0) {
    r.rate_hz = o.rate_hz;
  } else if (!in->imu_tk && mapping.rate_hz > 0 && !in->first.Has(Field::kT)) {
    r.rate_hz = mapping.rate_hz;
  } else if (const double m = MetaNumber(in->first, "rate_hz"); m > 0) {
    r.rate_hz = m;
  } else {
    r.rate_hz = MedianRate(logs[0], ReaderOptions(o, mapping));
    if (!(r.rate_hz > 0)) {
      ThrowInput({logs[0], 0, 0}, "cannot tell the sample rate: fewer than two distinct times",
                 "give the rate (--rate-hz) or more data");
    }
  }
  // The detector's and the noise buffers' sizes are counted in samples.
  if (!(r.rate_hz <= kMaxRateHz)) {
    ThrowInput({logs[0], 0, 0},
               "sample rate " + FormatDouble(r.rate_hz) + " Hz is not plausible (at most " +
                   FormatDouble(kMaxRateHz) + " Hz)",
               "check the log's rate_hz metadata and its t column (seconds), or give --rate-hz");
  }
}

}  // namespace

const std::string* Meta(const std::map<std::string, std::string>& m, const char* key) {
  auto it = m.find(key);
  return it == m.end() || it->second.empty() ? nullptr : &it->second;
}

std::string Fixed(double v, int digits) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

std::string NormUnit(std::string u) {
  for (char& c : u) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (u == "m/s2" || u == "m/s/s" || u == "mps2") return "m/s^2";
  if (u == "dps" || u == "deg/s" || u == "°/s") return "deg/s";
  if (u == "rad/sec") return "rad/s";
  if (u == "count" || u == "raw" || u == "lsb") return "counts";
  return u;
}

LogReaderOptions ReaderOptions(const IngestOptions& o, const ColumnMapping& mapping) {
  LogReaderOptions r;
  r.mapping = mapping;
  r.threads = o.threads;
  r.block_bytes = o.block_bytes;
  r.max_line_bytes = o.max_line_bytes;
  r.bad_lines = o.bad_rows;
  return r;
}

ResolvedInputs ResolveInputs(const IngestOptions& o, const std::vector<std::string>& logs,
                             const std::string& plan_path) {
  CheckOptions(o, logs);
  ResolvedInputs in;
  in.imu_tk = o.layout == Layout::kImuTk;
  if (!plan_path.empty()) in.plan = ReadPosePlan(plan_path);
  if (IsUlogFile(logs[0])) {
    ResolveUlog(o, logs, &in);
  } else if (IsDataflashFile(logs[0])) {
    ResolveDataflash(o, logs, &in);
  } else if (in.imu_tk) {
    in.mappings = {ColumnMapping::ImuTk(Field::kAx), ColumnMapping::ImuTk(Field::kGx)};
  } else {
    in.mappings.assign(logs.size(), o.columns);
    // A log without a time column takes its times from the rate option.
    for (ColumnMapping& m : in.mappings) {
      if (!(m.rate_hz > 0)) m.rate_hz = o.rate_hz;
    }
  }
  {
    LogReaderOptions ro = ReaderOptions(o, in.mappings[0]);
    ro.threads = 1;
    LogReader probe(logs[0], ro);
    in.first = probe.header();
  }
  ResolveColumns(o, &in);
  ResolveProfile(o, &in);
  ResolveUnits(o, &in);
  ResolveGravity(o, &in);
  ResolveSaturation(o, &in);
  ResolveTurnRate(o, &in);
  ResolveRate(o, logs, &in);
  ResolveChecks(o, &in);
  if (in.plan && !in.r.has_pose && !in.r.detector) {
    in.notes.push_back("pose plan given but not used");
  }
  return in;
}

}  // namespace internal

double SiToUnit(const std::string& unit_in, bool accel, double gravity_mps2) {
  const std::string unit = internal::NormUnit(unit_in);
  if (accel) {
    if (unit == "m/s^2") return 1;
    if (unit == "g") return 1 / gravity_mps2;
    if (unit == "mg") return 1000 / gravity_mps2;
    return 0;
  }
  if (unit == "rad/s") return 1;
  if (unit == "deg/s") return 180 / internal::kPi;
  if (unit == "mrad/s") return 1000;
  return 0;
}

bool ParseLayout(const std::string& name, Layout* layout) {
  if (name == "chambercal") {
    *layout = Layout::kChambercal;
  } else if (name == "imu_tk") {
    *layout = Layout::kImuTk;
  } else {
    return false;
  }
  return true;
}

bool ParseDetectStatic(const std::string& name, DetectStatic* mode) {
  if (name == "auto") {
    *mode = DetectStatic::kAuto;
  } else if (name == "on") {
    *mode = DetectStatic::kOn;
  } else if (name == "off") {
    *mode = DetectStatic::kOff;
  } else {
    return false;
  }
  return true;
}

}  // namespace chambercal::ingest
