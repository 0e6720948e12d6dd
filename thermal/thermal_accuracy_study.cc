// Monte-Carlo accuracy study of the temperature models on simulated sweeps
// with cubic truth (not a test: it prints the tables the thermal stage's
// accuracy claims are based on).
//
//   thermal_accuracy_study [--seeds N] [--scenario ideal|drift] [--criterion aic|aicc|loo|cubic]
//                          [--samples N] [--unit SEED] [--reference-free]
//
// For every noise seed: simulate 10 plateaus x 27 poses of one ADXL345 +
// ITG-3200 unit (datasets/simulator.h fast path), fit every plateau (fit
// stage, even/odd split), build the two-stage model and the joint refinement
// (same training poses), and compare the compensated output with the truth
// at 0.5 degC steps for +-1 g / +-100 deg/s on each axis. Reported per
// sensor and axis: the error curve (RMS over seeds and inputs at each
// temperature) and the model's propagated 1-sigma band, their maximum and
// RMS over temperature, and the ratio error / band.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "thermal/evaluation.h"
#include "thermal/export.h"
#include "thermal/joint_fit.h"
#include "thermal/thermal_fit.h"
#include "thermal/thermal_test_util.h"

namespace chambercal {
namespace {

constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;

struct Args {
  int seeds = 100;
  std::string scenario = "ideal";
  std::string criterion = "aic";
  int samples = 200;
  uint64_t unit = 3;
  bool reference_free = false;
};

double Display(Sensor s) { return s == Sensor::kAccel ? 1000.0 / kStandardGravity : kDegPerRad; }

void PrintTable(const char* name, const std::array<testing::CurveAccumulator, 2>& acc) {
  for (Sensor s : kSensors) {
    const testing::CurveAccumulator& a = acc[static_cast<int>(s)];
    const double f = Display(s);
    const Eigen::Vector3d me = a.MaxError() * f, re = a.RmsError() * f;
    const Eigen::Vector3d mb = a.MaxBand() * f, rb = a.RmsBand() * f, mr = a.MaxRatio();
    const Eigen::Vector3d ms = a.MaxSpread() * f, rs = a.RmsSpread() * f;
    std::printf(
        "%-16s %-5s %s  error max %.4f %.4f %.4f  rms %.4f %.4f %.4f | band max %.4f %.4f "
        "%.4f  rms %.4f %.4f %.4f | error/band: rms %.2f %.2f %.2f  max %.2f %.2f %.2f  "
        "pointwise max %.2f %.2f %.2f | error/noise spread: rms %.2f %.2f %.2f  max %.2f "
        "%.2f %.2f\n",
        name, SensorName(s), s == Sensor::kAccel ? "[mg]   " : "[deg/s]", me[0], me[1], me[2],
        re[0], re[1], re[2], mb[0], mb[1], mb[2], rb[0], rb[1], rb[2], re[0] / rb[0], re[1] / rb[1],
        re[2] / rb[2], me[0] / mb[0], me[1] / mb[1], me[2] / mb[2], mr[0], mr[1], mr[2],
        re[0] / rs[0], re[1] / rs[1], re[2] / rs[2], me[0] / ms[0], me[1] / ms[1], me[2] / ms[2]);
  }
}

int Main(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "missing value for %s\n", k.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (k == "--seeds")
      a.seeds = std::atoi(next().c_str());
    else if (k == "--scenario")
      a.scenario = next();
    else if (k == "--criterion")
      a.criterion = next();
    else if (k == "--samples")
      a.samples = std::atoi(next().c_str());
    else if (k == "--unit")
      a.unit = std::strtoull(next().c_str(), nullptr, 10);
    else if (k == "--reference-free")
      a.reference_free = true;
    else {
      std::fprintf(stderr, "unknown argument %s\n", k.c_str());
      return 2;
    }
  }
  ThermalOptions to;
  if (a.criterion == "aicc") to.criterion = ThermalOptions::Criterion::kAicc;
  if (a.criterion == "loo") to.criterion = ThermalOptions::Criterion::kLeaveOneOut;
  if (a.criterion == "cubic") to.fixed_order = 3;
  std::printf("scenario %s, criterion %s, %d seeds, unit %llu, %d samples per pose\n",
              a.scenario.c_str(), a.criterion.c_str(), a.seeds,
              static_cast<unsigned long long>(a.unit), a.samples);

  std::array<testing::CurveAccumulator, 2> two, joint, free;
  double t_joint = 0, t_free = 0;
  std::array<std::array<double, kNumParams>, 2> loo{};
  std::array<std::array<double, kNumParams>, 2> order_sum{};
  // Paired per-seed mean squared error (joint - two-stage), summed over axes.
  std::array<double, 2> d_sum{0, 0}, d_sq{0, 0};
  for (int seed = 0; seed < a.seeds; ++seed) {
    const testing::Sweep sweep =
        a.scenario == "drift"
            ? testing::SimulateDriftSweep(a.unit, 1000 + seed, testing::TenPlateaus(), a.samples,
                                          3.0)
            : testing::SimulateSweep(a.unit, 1000 + seed, testing::TenPlateaus(), a.samples);
    const FitArtifact fit = testing::FitSweep(sweep.plateaus);
    const ThermalModel m2 = FitThermalModel(to, fit, nullptr);
    if (seed == 0 && a.criterion == "first") {
      std::array<std::array<int, kNumParams>, 2> o;
      for (int s = 0; s < 2; ++s)
        for (int i = 0; i < kNumParams; ++i) o[s][i] = m2.params[s][i].order;
      to.orders = o;
    }
    auto t0 = std::chrono::steady_clock::now();
    JointOptions jo;
    if (getenv("GROW")) jo.grow_threshold = atof(getenv("GROW"));
    const ThermalModel mj = RefineThermalModel(jo, sweep.plateaus, &fit, m2, nullptr);
    t_joint += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      const AccuracyCurve c2 = CompareWithTruth(m2, sweep.truth, s, AccuracyOptions{});
      const AccuracyCurve cj = CompareWithTruth(mj, sweep.truth, s, AccuracyOptions{});
      two[si].Add(c2);
      joint[si].Add(cj);
      const double d = cj.RmsError().squaredNorm() - c2.RmsError().squaredNorm();
      d_sum[si] += d;
      d_sq[si] += d * d;
      for (int i = 0; i < kNumParams; ++i) {
        loo[si][i] += m2.params[si][i].loo_rms / a.seeds;
        order_sum[si][i] += static_cast<double>(m2.params[si][i].order) / a.seeds;
      }
    }
    if (a.reference_free) {
      JointOptions rf;
      rf.mode = JointOptions::Mode::kReferenceFree;
      t0 = std::chrono::steady_clock::now();
      const ThermalModel mf = RefineThermalModel(rf, sweep.plateaus, &fit, m2, nullptr);
      t_free += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      AccuracyOptions ao;
      ao.upper_triangular_gauge = true;
      free[0].Add(CompareWithTruth(mf, sweep.truth, Sensor::kAccel, ao));
      free[1].Add(CompareWithTruth(mf, sweep.truth, Sensor::kGyro, AccuracyOptions{}));
    }
    if (seed == 0) {
      ExportOptions eo;
      eo.counts_per_si = {256.0 / kStandardGravity, 14.375 * kDegPerRad};
      for (ExportFormat f : {ExportFormat::kPx4, ExportFormat::kArduPilot}) {
        eo.format = f;
        ExportSummary es;
        FormatExport(mj, eo, &es);
        std::printf("seed 0 joint model, %s\n", es.BriefReport().c_str());
      }
    }
  }
  std::printf(
      "\nerror curve = RMS over seeds and the 6 inputs at each temperature; band = the "
      "model's propagated 1-sigma, same RMS\n");
  PrintTable("two-stage", two);
  PrintTable("joint", joint);
  if (a.reference_free) PrintTable("ref-free joint", free);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const double mean = d_sum[si] / a.seeds;
    const double se = std::sqrt(std::max(0.0, d_sq[si] / a.seeds - mean * mean) / a.seeds);
    const double f = Display(s) * Display(s);
    std::printf(
        "%s: mean (joint - two-stage) squared RMS error over axes %.4g +- %.4g %s^2 "
        "(negative: joint better)\n",
        SensorName(s), mean * f, se * f, s == Sensor::kAccel ? "mg" : "(deg/s)");
  }
  std::printf("joint refinement %.3f s per sweep", t_joint / a.seeds);
  if (a.reference_free) std::printf(", reference-free %.3f s per sweep", t_free / a.seeds);
  std::printf(
      "\n\nleave-one-plateau-out prediction RMS per parameter (two-stage, mean over seeds; "
      "mean order)\n");
  for (Sensor s : kSensors) {
    for (int i = 0; i < kNumParams; ++i) {
      std::printf("  %-5s %-9s %.4g  (order %.2f)\n", SensorName(s), ParamNames()[i],
                  loo[static_cast<int>(s)][i], order_sum[static_cast<int>(s)][i]);
    }
  }
  return 0;
}

}  // namespace
}  // namespace chambercal

int main(int argc, char** argv) { return chambercal::Main(argc, argv); }
