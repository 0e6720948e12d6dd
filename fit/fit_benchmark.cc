// Fit time per plateau (27 poses, both sensors), Google Benchmark:
//   known orientation: FitStaticSensor for the accelerometer and the
//     gyroscope on simulator pose statistics (ADXL345 + ITG-3200, 400 samples
//     per pose, even/odd split);
//   reference-free: FitReferenceFree on 27 static poses and the 26 turns
//     between them (fit/testing/synthetic.h), including the covariance and
//     the Cramer-Rao bound.
#include <benchmark/benchmark.h>

#include "core/pose_plan.h"
#include "datasets/simulator.h"
#include "datasets/unit_model.h"
#include "fit/fit_stage.h"
#include "fit/reference_free.h"
#include "fit/static_fit.h"
#include "fit/testing/synthetic.h"

namespace chambercal {
namespace {

struct Fixture {
  TruthArtifact truth = DrawTruth(Adxl345Itg3200(), 1, false, kStandardGravity, 100.0);
  PosePlan plan = DefaultPosePlan(100);
  std::array<std::optional<SensorParams>, 2> nominal;
  std::array<std::optional<Eigen::Matrix3d>, 2> noise;
  Fixture() {
    const ChipModel chip = Adxl345Itg3200();
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      SensorParams p;
      p.k = Eigen::Vector3d::Constant(chip.sensor[si].nominal_counts_per_si);
      nominal[si] = p;
      const Eigen::Vector3d sigma = truth.noise_density[si] * std::sqrt(truth.rate_hz);
      noise[si] = Eigen::Matrix3d((sigma.cwiseAbs2().array() + 1.0 / 12).matrix().asDiagonal());
    }
  }
};

void BM_KnownOrientationPlateau(benchmark::State& state) {
  const Fixture f;
  const std::vector<PoseStats> ps = SimulatePoseStats(f.truth, f.plan, 25.0, 400, 7);
  std::array<std::vector<PoseObservation>, 2> obs;
  for (Sensor s : kSensors) {
    for (const PoseStats& p : ps) {
      PoseObservation o;
      o.pose = p.pose;
      o.s_true_si = TrueInput(s, f.plan.poses[f.plan.Find(p.pose)], f.truth.gravity_mps2);
      o.mean = p.mean[static_cast<int>(s)];
      o.sample_cov = p.cov[static_cast<int>(s)];
      o.n_samples = p.n_samples;
      o.train = p.pose % 2 == 0;
      obs[static_cast<int>(s)].push_back(o);
    }
  }
  for (auto _ : state) {
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      StaticFitResult r =
          FitStaticSensor(StaticFitOptions{}, s, obs[si], f.nominal[si], f.noise[si]);
      benchmark::DoNotOptimize(r);
    }
  }
}
BENCHMARK(BM_KnownOrientationPlateau)->Unit(benchmark::kMillisecond);

void BM_ReferenceFreePlateau(benchmark::State& state) {
  const Fixture f;
  testing::SyntheticOptions so;
  so.accel_sigma = f.truth.noise_density[0] * 10;
  so.gyro_sigma = f.truth.noise_density[1] * 10;
  const auto sim = testing::SimulateReferenceFree(f.truth.Evaluate(Sensor::kAccel, 25),
                                                  f.truth.Evaluate(Sensor::kGyro, 25),
                                                  testing::OrientationsFromPlan(f.plan, 3), so, 5);
  for (auto _ : state) {
    ReferenceFreeResult r =
        FitReferenceFree(StaticFitOptions{}, ReferenceFreeOptions{}, sim.data, f.nominal, f.noise);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_ReferenceFreePlateau)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace chambercal

BENCHMARK_MAIN();
