// Throughput of the simulator: rows per second for generation alone, for
// plain and gzip logs, and plateaus per second for the pose-statistics fast
// path. Usage: simulator_benchmark [OUT_DIR] (default: the system temp dir);
// the files written are removed at the end.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>

#include "datasets/simulator.h"

namespace {

using chambercal::SimulateOptions;

double Seconds(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The default sweep at 1 kHz: about 5 M rows.
SimulateOptions BenchOptions() {
  SimulateOptions o;
  o.rate_hz = 1000;
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  const std::filesystem::path base =
      argc > 1 ? std::filesystem::path(argv[1]) : std::filesystem::temp_directory_path();
  const std::filesystem::path dir = base / "chambercal_simulator_benchmark";
  std::printf("%-34s %12s %10s %12s %10s\n", "case", "rows", "time_s", "rows_per_s", "MB");

  {
    const SimulateOptions o = BenchOptions();
    long long checksum = 0;
    const auto start = std::chrono::steady_clock::now();
    const auto s = chambercal::SimulateRows(
        o, nullptr, [&](const chambercal::SimRow& r) { checksum += r.pose; });
    const double t = Seconds(start);
    std::printf("%-34s %12lld %10.2f %12.3g %10s  (checksum %lld)\n", "generate rows (no output)",
                s.rows, t, s.rows / t, "-", checksum);
  }
  for (int level : {-1, 1, 6}) {
    SimulateOptions o = BenchOptions();
    o.gzip = level > 0;
    if (level > 0) o.gzip_level = level;
    const auto start = std::chrono::steady_clock::now();
    const auto s = chambercal::Simulate(o, dir.string());
    const double t = Seconds(start);
    const std::string name =
        level < 0 ? "log.csv (plain)" : "log.csv.gz level " + std::to_string(level);
    std::printf("%-34s %12lld %10.2f %12.3g %10.1f\n", name.c_str(), s.rows, t, s.rows / t,
                s.log_file_bytes / 1e6);
  }
  std::filesystem::remove_all(dir);

  {
    const chambercal::TruthArtifact truth =
        chambercal::DrawTruth(chambercal::Adxl345Itg3200(), 1, false, 9.80665, 100);
    const chambercal::PosePlan plan = chambercal::DefaultPosePlan(100);
    const int plateaus = 500, samples = 400;
    const auto start = std::chrono::steady_clock::now();
    double checksum = 0;
    for (int i = 0; i < plateaus; ++i) {
      const auto stats = chambercal::SimulatePoseStats(truth, plan, -40.0 + 0.25 * i, samples, i);
      checksum += stats[0].mean[0][2];
    }
    const double t = Seconds(start);
    const long long rows = static_cast<long long>(plateaus) * plan.poses.size() * samples;
    std::printf(
        "%-34s %12lld %10.2f %12.3g %10s  (%d plateaus x 27 poses x %d samples, %.1f "
        "plateaus/s, checksum %.3f)\n",
        "SimulatePoseStats", rows, t, rows / t, "-", plateaus, samples, plateaus / t, checksum);
  }
  return 0;
}
