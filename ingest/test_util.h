// Test helpers for ingest/: files and synthetic chamber logs
// generated in the tests themselves (deterministic seeds).
#pragma once

#include <unistd.h>
#include <zlib.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/pose_plan.h"
#include "tests/temp_dir.h"

namespace chambercal::ingest::testing {

using chambercal::testing::TempDir;

inline void WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

inline void WriteGzip(const std::string& path, const std::string& text) {
  gzFile gz = gzopen(path.c_str(), "wb6");
  gzwrite(gz, text.data(), static_cast<unsigned>(text.size()));
  gzclose(gz);
}

inline std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Runs `f`, expects chambercal::Error of `kind` whose message contains every
// string of `parts`; returns the message.
template <typename F>
std::string ExpectError(F&& f, ErrorKind kind, const std::vector<std::string>& parts) {
  try {
    f();
  } catch (const Error& e) {
    const std::string what = e.what();
    if (e.kind() != kind) return "WRONG KIND: " + what;
    for (const auto& p : parts) {
      if (what.find(p) == std::string::npos) return "MISSING '" + p + "' IN: " + what;
    }
    return what;
  }
  return "NO ERROR";
}

// A synthetic chamber sweep in chambercal log v1.
struct SweepOptions {
  double rate_hz = 50;
  std::vector<double> plateaus_c = {20, 40};
  double ramp_c_per_min = 5;                    // between plateaus
  double soak_s = 150;                          // rest at +z before the poses, labelled -1
  double hold_s = 4;                            // per pose
  double move_s = 1;                            // between poses, labelled -1
  double dwell_s = 60;                          // rest after the last pose
  std::vector<int> poses = {0, 1, 2, 3, 4, 5};  // ids of DefaultPosePlan
  double rate_table_dps = 30;
  double accel_counts_per_mps2 = 1670.7;  // MPU-6050, +-2 g
  double gyro_counts_per_rads = 7505.7;   // MPU-6050, +-250 deg/s
  double gravity = 9.80665;
  double accel_noise = 3, gyro_noise = 4;  // counts per sample
  double temp_noise_c = 0.02;
  double temp_decimals = 2;
  bool pose_column = true;
  bool chamber_column = true;
  std::string header_extra;  // extra "# key: value" lines
  unsigned seed = 7;
  std::string line_end = "\n";
};

struct SweepTruth {
  struct PoseRun {
    int plateau, pose;
    double t_start, t_end;
    long long n;
  };
  std::vector<PoseRun> runs;
  std::vector<std::pair<double, double>> plateau_spans;  // poses' time range per plateau
  long long rows = 0;
};

inline std::string MakeSweep(const SweepOptions& o, SweepTruth* truth = nullptr) {
  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> normal(0, 1);
  const PosePlan plan = DefaultPosePlan(o.rate_table_dps);
  std::string out = "# format: chambercal-log/1\n# unit: synth-1\n# sensor: mpu6050\n";
  out += "# rate_hz: " + std::to_string(static_cast<int>(o.rate_hz)) + "\n" + o.header_extra;
  out += "t,temp_c,ax,ay,az,gx,gy,gz";
  if (o.pose_column) out += ",pose";
  if (o.chamber_column) out += ",chamber_c";
  out += o.line_end;
  long long i = 0;
  double temp = o.plateaus_c.front();
  const double dt = 1 / o.rate_hz;
  const double deg = 3.14159265358979323846 / 180;
  char buf[256];
  auto emit = [&](int n, int pose_label, const Eigen::Vector3d& up, const Eigen::Vector3d& rate_dps,
                  double temp_rate_c_per_s, double chamber) {
    for (int k = 0; k < n; ++k, ++i) {
      const double t = static_cast<double>(i) * dt;
      temp += temp_rate_c_per_s * dt;
      const double scale = std::pow(10.0, o.temp_decimals);
      const double tq = std::round((temp + o.temp_noise_c * normal(rng)) * scale) / scale;
      long long a[3], g[3];
      for (int j = 0; j < 3; ++j) {
        a[j] =
            std::llround(up[j] * o.gravity * o.accel_counts_per_mps2 + o.accel_noise * normal(rng));
        g[j] =
            std::llround(rate_dps[j] * deg * o.gyro_counts_per_rads + o.gyro_noise * normal(rng));
      }
      int len =
          std::snprintf(buf, sizeof(buf), "%.10g,%.*f,%lld,%lld,%lld,%lld,%lld,%lld", t,
                        static_cast<int>(o.temp_decimals), tq, a[0], a[1], a[2], g[0], g[1], g[2]);
      out.append(buf, static_cast<size_t>(len));
      if (o.pose_column) out += "," + std::to_string(pose_label);
      if (o.chamber_column) {
        len = std::snprintf(buf, sizeof(buf), ",%.2f", chamber);
        out.append(buf, static_cast<size_t>(len));
      }
      out += o.line_end;
    }
  };
  const Eigen::Vector3d z = Eigen::Vector3d::UnitZ(), zero = Eigen::Vector3d::Zero();
  for (size_t p = 0; p < o.plateaus_c.size(); ++p) {
    const double sp = o.plateaus_c[p];
    if (p > 0) {
      const double d = sp - temp;
      const double dur = std::abs(d) / (o.ramp_c_per_min / 60);
      emit(static_cast<int>(std::round(dur * o.rate_hz)), -1, z, zero, d / dur, sp);
      temp = sp;
    }
    emit(static_cast<int>(o.soak_s * o.rate_hz), -1, z, zero, 0, sp);
    double first = -1, last = -1;
    for (int id : o.poses) {
      const Pose& pose = plan.poses[static_cast<size_t>(id)];
      emit(static_cast<int>(o.move_s * o.rate_hz), -1, z, zero, 0, sp);
      const double t0 = static_cast<double>(i) * dt;
      const int n = static_cast<int>(o.hold_s * o.rate_hz);
      emit(n, id, pose.up, pose.rate_dps, 0, sp);
      const double t1 = static_cast<double>(i - 1) * dt;
      if (first < 0) first = t0;
      last = t1;
      if (truth) truth->runs.push_back({static_cast<int>(p), id, t0, t1, n});
    }
    if (truth) truth->plateau_spans.push_back({first, last});
    emit(static_cast<int>(o.dwell_s * o.rate_hz), -1, z, zero, 0, sp);
  }
  if (truth) truth->rows = i;
  return out;
}

}  // namespace chambercal::ingest::testing
