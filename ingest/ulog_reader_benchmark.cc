// Throughput of the PX4 ULog reader and of ingest on a large generated ULog.
//
//   ulog_reader_benchmark [--benchmark_filter=...]
//
// The log is generated once into $CHAMBERCAL_ULOG_BENCH (default
// /tmp/chambercal_ulog_bench.ulg) with $CHAMBERCAL_ULOG_BENCH_MB megabytes
// (default 300): three IMU instances (sensor_accel and sensor_gyro, 47 bytes
// per message with their headers) at 1 kHz each, as a flight controller's
// thermal-calibration log holds them, plus a vehicle_status topic at 10 Hz,
// a sync message every second; the board rests at one temperature. A file
// there of another size is written anew. Reported
// per benchmark: MB/s of the file (bytes_per_second) over wall time, CPU time
// of the whole process and its peak resident memory so far.
//
// BM_UlogScan reads every sample (ScanUlog: the instance list), BM_UlogRows
// the rows of one sensor_accel instance (LogReader), BM_UlogIngest runs the
// ingest stage on one instance (the file is read three times: the instance
// list, and the accelerometer and gyroscope streams).
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "datasets/ulog_writer.h"
#include "ingest/ingest.h"
#include "ingest/log_reader.h"
#include "ingest/ulog_reader.h"

namespace chambercal::ingest {
namespace {

std::string BenchPath() {
  const char* p = std::getenv("CHAMBERCAL_ULOG_BENCH");
  return p ? p : "/tmp/chambercal_ulog_bench.ulg";
}

long long BenchBytes() {
  const char* mb = std::getenv("CHAMBERCAL_ULOG_BENCH_MB");
  return static_cast<long long>((mb ? std::atof(mb) : 300.0) * 1e6);
}

// Writes a log of at least `bytes` bytes (up to 1 MiB more) to `path`.
void Generate(const std::string& path, long long bytes) {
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

const std::string& Log() {
  static const std::string path = [] {
    const std::string p = BenchPath();
    std::error_code ec;
    const auto size = std::filesystem::file_size(p, ec);
    if (ec || static_cast<long long>(size) < BenchBytes() ||
        static_cast<long long>(size) > BenchBytes() + (2 << 20)) {
      Generate(p, BenchBytes());
    }
    return p;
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

void BM_UlogScan(benchmark::State& state) {
  for (auto _ : state) {
    const UlogScan scan = ScanUlog(Log());
    benchmark::DoNotOptimize(scan.instances.size());
  }
  Finish(state, Log());
}

void BM_UlogRows(benchmark::State& state) {
  LogReaderOptions o;
  for (auto _ : state) {
    LogReader reader(Log(), o);
    long long rows = 0;
    while (const RowBatch* b = reader.Next()) rows += static_cast<long long>(b->rows.size());
    benchmark::DoNotOptimize(rows);
    state.counters["rows_M"] = static_cast<double>(rows) / 1e6;
  }
  Finish(state, Log());
}

void BM_UlogIngest(benchmark::State& state) {
  IngestOptions o;
  o.ulog_instance = 0;
  for (auto _ : state) {
    IngestStageSummary summary;
    PlateausArtifact a = Ingest(o, {Log()}, "", &summary);
    benchmark::DoNotOptimize(a.plateaus.size());
    state.counters["rows_M"] = static_cast<double>(summary.rows_read) / 1e6;
  }
  Finish(state, Log());
}

void Timed(benchmark::internal::Benchmark* b) {
  b->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();
}

BENCHMARK(BM_UlogScan)->Apply(Timed)->Iterations(3);
BENCHMARK(BM_UlogRows)->Apply(Timed)->Iterations(3);
BENCHMARK(BM_UlogIngest)->Apply(Timed)->Iterations(2);

}  // namespace
}  // namespace chambercal::ingest

BENCHMARK_MAIN();
