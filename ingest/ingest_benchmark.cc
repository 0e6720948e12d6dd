// Throughput of the ingest stage on a large generated log.
//
//   ingest_benchmark [--benchmark_filter=...]
//
// The log (chambercal log v1 at 1 kHz, ~44 bytes per row, like `chambercal
// simulate` writes: mostly rests labelled -1 with tumbles of settled poses)
// is generated once into $CHAMBERCAL_BENCH_LOG (default
// /tmp/chambercal_ingest_bench.csv) with $CHAMBERCAL_BENCH_MB megabytes
// (default 300), and a gzip copy next to it. A file there that this
// benchmark did not write (no "# generated_by: ingest_benchmark" line) is
// never overwritten: it is the log benchmarked, with the plan beside it
// (<log>.plan.csv) when there is one. Reported per benchmark: MB/s of
// input (bytes_per_second) over wall time, CPU time of the whole process
// (all threads) and the process's peak resident memory so far.
//
// BM_CountLines is the `wc -l` baseline (read(2) + memchr over the file).
// The generated log's times have 3 decimals; a log at 1024 Hz (10 decimals:
// the log.csv of `chambercal simulate --rate-hz 1024`) as
// $CHAMBERCAL_BENCH_LOG shows the parser on long fields.
//
// PX4 ULog: a log generated once into $CHAMBERCAL_ULOG_BENCH (default
// /tmp/chambercal_ulog_bench.ulg) with $CHAMBERCAL_ULOG_BENCH_MB megabytes
// (default 300; a file there of another size is written anew): three IMU
// instances (sensor_accel and sensor_gyro, 47 bytes per message with their
// headers) at 1 kHz each, as a flight controller's thermal-calibration log
// holds them, a vehicle_status topic at 10 Hz and a sync message every
// second; the board rests at one temperature. BM_UlogScan reads every
// sample (ScanUlog: the instance list), BM_UlogRows the rows of one
// sensor_accel instance (LogReader), BM_UlogIngest the ingest stage on one
// instance (static intervals detected: two passes, each reading the
// accelerometer and the gyroscope stream, after the instance list).
#include <benchmark/benchmark.h>
#include <fcntl.h>
#include <sys/resource.h>
#include <unistd.h>
#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>

#include "core/pose_plan.h"
#include "ingest/ingest.h"
#include "datasets/ulog_writer.h"
#include "ingest/log_reader.h"
#include "ingest/ulog_reader.h"

namespace chambercal::ingest {
namespace {

std::string BenchPath() {
  const char* p = std::getenv("CHAMBERCAL_BENCH_LOG");
  return p ? p : "/tmp/chambercal_ingest_bench.csv";
}

long long BenchBytes() {
  const char* mb = std::getenv("CHAMBERCAL_BENCH_MB");
  return static_cast<long long>((mb ? std::atof(mb) : 300.0) * 1e6);
}

std::string PlanPath() { return BenchPath() + ".plan.csv"; }

// Whether the file at path is a log this benchmark generated.
bool Generated(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) return false;
  char head[256] = {0};
  const size_t got = std::fread(head, 1, sizeof(head) - 1, f);
  std::fclose(f);
  return std::string(head, got).find("\n# generated_by: ingest_benchmark\n") != std::string::npos;
}

// Writes the log: plateaus of 20 min at 1 kHz (a 15 min rest, a 27-pose
// tumble of 4 s poses and 1 s moves, a dwell) and 10 min ramps at 5 deg C/min,
// until the size is reached.
void Generate(const std::string& path, long long bytes) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) std::abort();
  std::setvbuf(f, nullptr, _IOFBF, 1 << 22);
  std::fputs(
      "# format: chambercal-log/1\n# generated_by: ingest_benchmark\n# unit: bench-1\n"
      "# sensor: adxl345_itg3200\n"
      "# rate_hz: 1000\n# gravity_mps2: 9.80665\n"
      "t,temp_c,ax,ay,az,gx,gy,gz,pose,chamber_c\n",
      f);
  const PosePlan plan = DefaultPosePlan(100);
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 1);
  long long written = 0, i = 0;
  double temp = -40, sp = -40;
  char buf[160];
  auto row = [&](const Eigen::Vector3d& up, const Eigen::Vector3d& rate_dps, int pose) {
    const double t = static_cast<double>(i++) * 1e-3;
    const int len =
        std::snprintf(buf, sizeof(buf), "%.3f,%.2f,%d,%d,%d,%d,%d,%d,%d,%.2f\n", t,
                      std::round((temp + 0.01 * n(rng)) * 100) / 100,
                      static_cast<int>(std::lround(up[0] * 256 + 1.2 * n(rng))),
                      static_cast<int>(std::lround(up[1] * 256 + 1.2 * n(rng))),
                      static_cast<int>(std::lround(up[2] * 256 + 1.6 * n(rng))),
                      static_cast<int>(std::lround(rate_dps[0] * 14.375 + 13 * n(rng))),
                      static_cast<int>(std::lround(rate_dps[1] * 14.375 + 13 * n(rng))),
                      static_cast<int>(std::lround(rate_dps[2] * 14.375 + 13 * n(rng))), pose, sp);
    std::fwrite(buf, 1, static_cast<size_t>(len), f);
    written += len;
  };
  const Eigen::Vector3d z = Eigen::Vector3d::UnitZ(), zero = Eigen::Vector3d::Zero();
  while (written < bytes) {
    for (int k = 0; k < 900000 && written < bytes; ++k) row(z, zero, -1);
    for (const Pose& p : plan.poses) {
      for (int k = 0; k < 1000 && written < bytes; ++k) row(z, Eigen::Vector3d(0, 90, 0), -1);
      for (int k = 0; k < 4000 && written < bytes; ++k) row(p.up, p.rate_dps, p.id);
    }
    for (int k = 0; k < 165000 && written < bytes; ++k) row(z, zero, -1);
    const double next = sp + 50 > 85 ? -40 : sp + 50;
    for (int k = 0; k < 600000 && written < bytes; ++k) {
      temp += (next - sp) / 600000;
      row(z, zero, -1);
    }
    sp = temp = next;
  }
  std::fclose(f);
  std::FILE* pf = std::fopen(PlanPath().c_str(), "wb");
  const std::string text = FormatPosePlan(plan);
  std::fwrite(text.data(), 1, text.size(), pf);
  std::fclose(pf);
}

void GzipCopy(const std::string& from, const std::string& to) {
  std::FILE* in = std::fopen(from.c_str(), "rb");
  gzFile out = gzopen(to.c_str(), "wb6");
  std::vector<char> buf(1 << 20);
  while (size_t got = std::fread(buf.data(), 1, buf.size(), in)) {
    gzwrite(out, buf.data(), static_cast<unsigned>(got));
  }
  gzclose(out);
  std::fclose(in);
}

const std::string& Log() {
  static const std::string path = [] {
    const std::string p = BenchPath();
    std::error_code ec;
    const auto size = std::filesystem::file_size(p, ec);
    const bool missing = ec && !std::filesystem::exists(p);
    if (missing || (Generated(p) && (static_cast<long long>(size) < BenchBytes() ||
                                     static_cast<long long>(size) > BenchBytes() + 1000))) {
      Generate(p, BenchBytes());
      std::filesystem::remove(p + ".gz", ec);
    }
    return p;
  }();
  return path;
}

const std::string& GzLog() {
  static const std::string path = [] {
    const std::string gz = Log() + ".gz";
    if (!std::filesystem::exists(gz)) GzipCopy(Log(), gz);
    return gz;
  }();
  return path;
}

void Finish(benchmark::State& state, const std::string& path) {
  state.SetBytesProcessed(state.iterations() *
                          static_cast<int64_t>(std::filesystem::file_size(path)));
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  state.counters["peak_rss_MB"] = static_cast<double>(ru.ru_maxrss) / 1024.0;
}

void BM_CountLines(benchmark::State& state) {
  const std::string& path = Log();
  std::vector<char> buf(1 << 20);
  for (auto _ : state) {
    const int fd = ::open(path.c_str(), O_RDONLY);
    long long lines = 0;
    ssize_t got;
    while ((got = ::read(fd, buf.data(), buf.size())) > 0) {
      const char* p = buf.data();
      const char* end = p + got;
      while ((p = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p))))) {
        ++lines;
        ++p;
      }
    }
    ::close(fd);
    benchmark::DoNotOptimize(lines);
  }
  Finish(state, path);
}

void ReadAllRows(benchmark::State& state, const LogReaderOptions& o) {
  const std::string& path = Log();
  for (auto _ : state) {
    LogReader reader(path, o);
    long long rows = 0;
    while (const RowBatch* b = reader.Next()) rows += static_cast<long long>(b->rows.size());
    benchmark::DoNotOptimize(rows);
  }
  Finish(state, path);
}

void BM_Reader(benchmark::State& state) {
  LogReaderOptions o;
  o.threads = static_cast<int>(state.range(0));
  ReadAllRows(state, o);
}

void RunIngest(benchmark::State& state, const std::string& path) {
  IngestOptions o;
  o.threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    IngestStageSummary summary;
    const std::string plan = std::filesystem::exists(PlanPath()) ? PlanPath() : std::string();
    PlateausArtifact a = Ingest(o, {path}, plan, &summary);
    benchmark::DoNotOptimize(a.plateaus.size());
    state.counters["rows_M"] = static_cast<double>(summary.rows_read) / 1e6;
  }
  Finish(state, path);
}

void BM_Ingest(benchmark::State& state) { RunIngest(state, Log()); }
void BM_IngestGzip(benchmark::State& state) { RunIngest(state, GzLog()); }

// ---- PX4 ULog
std::string UlogBenchPath() {
  const char* p = std::getenv("CHAMBERCAL_ULOG_BENCH");
  return p ? p : "/tmp/chambercal_ulog_bench.ulg";
}

long long UlogBenchBytes() {
  const char* mb = std::getenv("CHAMBERCAL_ULOG_BENCH_MB");
  return static_cast<long long>((mb ? std::atof(mb) : 300.0) * 1e6);
}

// Writes a log of at least `bytes` bytes (up to 1 MiB more) to `path`.
void GenerateUlog(const std::string& path, long long bytes) {
  UlogWriter w(0);
  w.Info("char[3] sys_name", "PX4");
  w.Format(kUlogSensorAccelFormat);
  w.Format(kUlogSensorGyroFormat);
  w.Format("vehicle_status:uint64_t timestamp;uint8_t arming_state;uint8_t[7] _padding0;");
  for (int m = 0; m < 3; ++m) {
    w.AddLogged(static_cast<uint16_t>(2 * m), static_cast<uint8_t>(m), "sensor_accel");
    w.AddLogged(static_cast<uint16_t>(2 * m + 1), static_cast<uint8_t>(m), "sensor_gyro");
  }
  w.AddLogged(10, 0, "vehicle_status");
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) std::abort();
  std::mt19937_64 rng(3);
  std::normal_distribution<float> noise(0, 1);
  long long written = 0;
  for (uint64_t k = 0; written < bytes; ++k) {
    const uint64_t t = 1000000 + 1000 * k;
    for (int m = 0; m < 3; ++m) {
      UlogImuSample a, g;
      a.timestamp_sample_us = g.timestamp_sample_us = t + 17 * static_cast<uint64_t>(m);
      a.timestamp_us = a.timestamp_sample_us + 300;
      g.timestamp_us = a.timestamp_sample_us + 250;
      a.device_id = g.device_id = 2424842 + static_cast<uint32_t>(m);
      a.temperature = g.temperature = 40.0f + 0.01f * noise(rng);
      a.x = 0.02f * noise(rng);
      a.y = 0.02f * noise(rng);
      a.z = -9.81f + 0.02f * noise(rng);
      g.x = 0.002f * noise(rng);
      g.y = 0.002f * noise(rng);
      g.z = 0.002f * noise(rng);
      w.Data(static_cast<uint16_t>(2 * m + 1), UlogImuPayload(g));
      w.Data(static_cast<uint16_t>(2 * m), UlogImuPayload(a));
    }
    if (k % 100 == 0) w.Data(10, std::string(9, '\0'));
    if (k % 1000 == 0) w.Sync();
    if (w.size() > (1u << 20)) {
      written += static_cast<long long>(std::fwrite(w.bytes().data(), 1, w.size(), f));
      w.mutable_bytes().clear();
    }
  }
  std::fwrite(w.bytes().data(), 1, w.size(), f);
  std::fclose(f);
}

const std::string& UlogLog() {
  static const std::string path = [] {
    const std::string p = UlogBenchPath();
    std::error_code ec;
    const auto size = std::filesystem::file_size(p, ec);
    if (ec || static_cast<long long>(size) < UlogBenchBytes() ||
        static_cast<long long>(size) > UlogBenchBytes() + (2 << 20)) {
      GenerateUlog(p, UlogBenchBytes());
    }
    return p;
  }();
  return path;
}

void BM_UlogScan(benchmark::State& state) {
  for (auto _ : state) {
    const UlogScan scan = ScanUlog(UlogLog());
    benchmark::DoNotOptimize(scan.instances.size());
  }
  Finish(state, UlogLog());
}

void BM_UlogRows(benchmark::State& state) {
  LogReaderOptions o;
  for (auto _ : state) {
    LogReader reader(UlogLog(), o);
    long long rows = 0;
    while (const RowBatch* b = reader.Next()) rows += static_cast<long long>(b->rows.size());
    benchmark::DoNotOptimize(rows);
    state.counters["rows_M"] = static_cast<double>(rows) / 1e6;
  }
  Finish(state, UlogLog());
}

void BM_UlogIngest(benchmark::State& state) {
  IngestOptions o;
  o.ulog_instance = 0;
  for (auto _ : state) {
    IngestStageSummary summary;
    PlateausArtifact a = Ingest(o, {UlogLog()}, "", &summary);
    benchmark::DoNotOptimize(a.plateaus.size());
    state.counters["rows_M"] = static_cast<double>(summary.rows_read) / 1e6;
  }
  Finish(state, UlogLog());
}


// What every benchmark here reports: milliseconds of wall time, and the CPU
// time of the whole process.
void Timed(benchmark::internal::Benchmark* b) {
  b->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();
}

BENCHMARK(BM_CountLines)->Apply(Timed)->Iterations(3);
BENCHMARK(BM_Reader)->Arg(1)->Arg(2)->Apply(Timed)->Iterations(2);
BENCHMARK(BM_Ingest)->Arg(1)->Arg(2)->Apply(Timed)->Iterations(2);
BENCHMARK(BM_IngestGzip)->Arg(1)->Arg(2)->Apply(Timed)->Iterations(1);
BENCHMARK(BM_UlogScan)->Apply(Timed)->Iterations(3);
BENCHMARK(BM_UlogRows)->Apply(Timed)->Iterations(3);
BENCHMARK(BM_UlogIngest)->Apply(Timed)->Iterations(2);

}  // namespace
}  // namespace chambercal::ingest

BENCHMARK_MAIN();
