// Benchmarks of the temperature models on a simulated sweep of 10 plateaus x
// 27 poses (all poses used, the problem size of the thermal stage's timing
// target: < 1 s for the known-orientation joint refinement).
#include <benchmark/benchmark.h>

#include "thermal/joint_fit.h"
#include "thermal/thermal_fit.h"
#include "thermal/thermal_test_util.h"

namespace chambercal {
namespace {

struct Fixture {
  testing::Sweep sweep;
  FitArtifact fit;
  ThermalModel two_stage;
  Fixture() {
    sweep = testing::SimulateSweep(3, 7, testing::TenPlateaus(), 200);
    fit = testing::FitSweep(sweep.plateaus, FitStageOptions::Split::kAll);
    two_stage = FitThermalModel(ThermalOptions{}, fit, nullptr);
  }
};

const Fixture& Data() {
  static const Fixture f;
  return f;
}

void BM_TwoStage(benchmark::State& state) {
  const Fixture& f = Data();
  for (auto _ : state) benchmark::DoNotOptimize(FitThermalModel(ThermalOptions{}, f.fit, nullptr));
}
BENCHMARK(BM_TwoStage)->Unit(benchmark::kMillisecond);

void BM_JointKnownOrientation(benchmark::State& state) {
  const Fixture& f = Data();
  JointOptions o;
  o.poses = JointOptions::PoseSelection::kAll;
  JointSummary s;
  for (auto _ : state) {
    benchmark::DoNotOptimize(RefineThermalModel(o, f.sweep.plateaus, &f.fit, f.two_stage, &s));
  }
  state.counters["poses"] = s.sensor[0].poses;
  state.counters["unknowns"] = s.sensor[0].coefficients + s.sensor[1].coefficients;
  state.counters["iterations"] = s.sensor[0].iterations + s.sensor[1].iterations;
}
BENCHMARK(BM_JointKnownOrientation)->Unit(benchmark::kMillisecond);

void BM_JointReferenceFree(benchmark::State& state) {
  const Fixture& f = Data();
  JointOptions o;
  o.mode = JointOptions::Mode::kReferenceFree;
  o.poses = JointOptions::PoseSelection::kAll;
  JointSummary s;
  for (auto _ : state) {
    benchmark::DoNotOptimize(RefineThermalModel(o, f.sweep.plateaus, &f.fit, f.two_stage, &s));
  }
  state.counters["poses"] = s.sensor[0].poses;
  state.counters["unknowns"] =
      s.sensor[0].coefficients + s.sensor[0].nuisance + s.sensor[1].coefficients;
  state.counters["iterations"] = s.sensor[0].iterations + s.sensor[1].iterations;
  state.counters["covariance_ms"] = 1e3 * s.sensor[0].covariance_seconds;
}
BENCHMARK(BM_JointReferenceFree)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace chambercal

BENCHMARK_MAIN();
