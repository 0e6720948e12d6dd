// Monte-Carlo study of the per-plateau estimator against its Cramer-Rao
// bound, in both modes, on an ADXL345 + ITG-3200 unit (datasets/unit_model.h,
// parameters at 25 degC) with the default 27-pose plan.
//
//   known orientation: pose statistics from the simulator's fast path
//     (datasets/simulator.h SimulatePoseStats: the log's noise and rounding
//     model, samples_per_pose per pose), FitStaticSensor per sensor;
//   reference-free: static holds at the plan's 27 up vectors (random yaws,
//     fixed for all trials) and turns between them
//     (fit/testing/synthetic.h), FitReferenceFree.
//
// For every parameter: mean error, RMS error, empirical standard deviation,
// mean reported standard deviation and the Cramer-Rao standard deviation at
// the truth, with the noise the sensor has (per-sample variance
// (density * sqrt(rate))^2 + 1/12 count^2, see NoiseSampleCovariance). The
// reference-free bound is the Schur complement of the Fisher information
// with the per-pose gravity directions as nuisance parameters, accelerometer
// data only for the accelerometer, and accelerometer + gyroscope data with
// the accelerometer parameters also eliminated for the gyroscope
// (ReferenceFreeCramerRao). Reference-free errors are taken against the
// truth expressed in the accelerometer's gauge frame.
//
// Prints markdown tables; with --check exits 1 when, in known-orientation
// mode, any RMS error / CRB exceeds 1.10 or any reported standard deviation
// is off the empirical one by more than 10 %.
//
//   fit_montecarlo [--trials N] [--mode known|reference-free|both] [--seed S]
//                  [--samples-per-pose N] [--split even-odd|all] [--joint on|off]
//                  [--check]
//
// --joint selects ReferenceFreeOptions::joint (default: the library default).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "core/pose_plan.h"
#include "datasets/random.h"
#include "datasets/simulator.h"
#include "datasets/unit_model.h"
#include "fit/fit_stage.h"
#include "fit/reference_free.h"
#include "fit/static_fit.h"
#include "fit/testing/synthetic.h"

namespace chambercal {
namespace {

struct Args {
  int trials = 1000;
  std::string mode = "both";
  uint64_t seed = 1;
  int samples_per_pose = 400;  // 4 s holds at 100 Hz, as the simulator's default fixture
  bool even_odd = true;
  bool check = false;
  bool joint = ReferenceFreeOptions{}.joint;
};

// Per-parameter accumulators over trials.
struct Stats {
  ParamVector sum = ParamVector::Zero(), sum_sq = ParamVector::Zero();
  ParamVector reported_var = ParamVector::Zero();
  int n = 0;
  void Add(const ParamVector& error, const ParamMatrix& cov) {
    sum += error;
    sum_sq += error.cwiseAbs2();
    reported_var += cov.diagonal();
    ++n;
  }
};

struct Verdict {
  double worst_rms_over_crb = 0;
  double worst_reported_off = 0;  // max |reported / empirical - 1|
};

const char* Unit(Sensor s, int i) {
  if (i < 3) return s == Sensor::kAccel ? "counts/(m/s^2)" : "counts/(rad/s)";
  if (i < 6) return "counts";
  return "rad";
}

Verdict PrintTable(const char* title, Sensor sensor, const Stats& st, const ParamVector& truth,
                   const ParamMatrix& crb, const std::vector<int>& fixed) {
  Verdict v;
  std::printf("\n#### %s: %s (%d trials)\n\n", title, SensorName(sensor), st.n);
  std::printf(
      "| parameter | unit | truth | mean error | RMS error | empirical std | reported std | CRB "
      "std "
      "| RMS / CRB | reported / empirical |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|\n");
  for (int i = 0; i < kNumParams; ++i) {
    const bool is_fixed = std::find(fixed.begin(), fixed.end(), i) != fixed.end();
    if (is_fixed) {
      std::printf("| %s | %s | 0 (gauge) | - | - | - | - | - | - | - |\n", ParamNames()[i],
                  Unit(sensor, i));
      continue;
    }
    const double n = st.n;
    const double mean = st.sum[i] / n;
    const double rms = std::sqrt(st.sum_sq[i] / n);
    const double emp = std::sqrt(std::max(0.0, (st.sum_sq[i] - n * mean * mean) / (n - 1)));
    const double rep = std::sqrt(st.reported_var[i] / n);
    const double bound = std::sqrt(crb(i, i));
    const double ratio = rms / bound, rep_ratio = rep / emp;
    v.worst_rms_over_crb = std::max(v.worst_rms_over_crb, ratio);
    v.worst_reported_off = std::max(v.worst_reported_off, std::abs(rep_ratio - 1));
    std::printf("| %s | %s | %.6g | %.3g | %.4g | %.4g | %.4g | %.4g | %.3f | %.3f |\n",
                ParamNames()[i], Unit(sensor, i), truth[i], mean, rms, emp, rep, bound, ratio,
                rep_ratio);
  }
  std::printf("\nworst RMS/CRB %.3f, worst |reported/empirical - 1| %.3f\n", v.worst_rms_over_crb,
              v.worst_reported_off);
  return v;
}

Eigen::Matrix3d CrbSampleCov(const TruthArtifact& truth, Sensor s) {
  const Eigen::Vector3d sigma = truth.noise_density[static_cast<int>(s)] * std::sqrt(truth.rate_hz);
  const double q = TruthIsSi(truth) ? 0.0 : 1.0;
  return Eigen::Matrix3d((sigma.cwiseAbs2().array() + q * q / 12.0).matrix().asDiagonal());
}

std::array<std::optional<SensorParams>, 2> Nominals(const ChipModel& chip) {
  std::array<std::optional<SensorParams>, 2> out;
  for (Sensor s : kSensors) {
    SensorParams p;
    p.k = Eigen::Vector3d::Constant(chip.sensor[static_cast<int>(s)].nominal_counts_per_si);
    out[static_cast<int>(s)] = p;
  }
  return out;
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Verdict RunKnown(const Args& a, const TruthArtifact& truth, const ChipModel& chip) {
  const PosePlan plan = DefaultPosePlan(100);
  const auto nominal = Nominals(chip);
  std::array<Stats, 2> stats;
  std::array<ParamMatrix, 2> crb;
  std::array<ParamVector, 2> theta;
  int failures = 0;
  double fit_s = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int t = 0; t < a.trials; ++t) {
    const std::vector<PoseStats> ps =
        SimulatePoseStats(truth, plan, 25.0, a.samples_per_pose, SimMixSeed(a.seed, t));
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      std::vector<PoseObservation> obs;
      for (const PoseStats& p : ps) {
        PoseObservation o;
        o.pose = p.pose;
        o.s_true_si = TrueInput(s, plan.poses[plan.Find(p.pose)], truth.gravity_mps2);
        o.mean = p.mean[si];
        o.sample_cov = p.cov[si];
        o.n_samples = p.n_samples;
        o.train = !a.even_odd || p.pose % 2 == 0;
        obs.push_back(o);
      }
      const SensorParams true_params = truth.Evaluate(s, 25.0);
      if (t == 0) {
        theta[si] = true_params.ToVector();
        crb[si] = CramerRaoBound(true_params, obs, CrbSampleCov(truth, s));
      }
      const auto f0 = std::chrono::steady_clock::now();
      const StaticFitResult r =
          FitStaticSensor(StaticFitOptions{}, s, obs, nominal[si], CrbSampleCov(truth, s));
      fit_s += Seconds(f0);
      if (!r.fit.converged) ++failures;
      stats[si].Add(r.fit.params - theta[si], r.fit.covariance);
    }
  }
  std::printf("\n### Known orientation: %d plateaus, %d samples per pose, %s split, %d pose plan\n",
              a.trials, a.samples_per_pose, a.even_odd ? "even/odd (14/13)" : "all", 27);
  std::printf(
      "\nfit time %.2f ms per plateau (both sensors), %.1f s total with simulation; "
      "%d fits not converged\n",
      1e3 * fit_s / a.trials, Seconds(t0), failures);
  Verdict v;
  for (Sensor s : kSensors) {
    const Verdict w = PrintTable("Known orientation", s, stats[static_cast<int>(s)],
                                 theta[static_cast<int>(s)], crb[static_cast<int>(s)], {});
    v.worst_rms_over_crb = std::max(v.worst_rms_over_crb, w.worst_rms_over_crb);
    v.worst_reported_off = std::max(v.worst_reported_off, w.worst_reported_off);
  }
  if (failures > 0) v.worst_rms_over_crb = 1e9;
  return v;
}

Verdict RunReferenceFree(const Args& a, const TruthArtifact& truth, const ChipModel& chip) {
  const SensorParams accel = truth.Evaluate(Sensor::kAccel, 25.0);
  const SensorParams gyro = truth.Evaluate(Sensor::kGyro, 25.0);
  const Eigen::Matrix3d gauge = AccelGaugeFromPlatform(accel);
  const std::array<SensorParams, 2> want = {InFrame(accel, gauge), InFrame(gyro, gauge)};
  const auto orient = testing::OrientationsFromPlan(DefaultPosePlan(100), SimMixSeed(a.seed, 999));
  testing::SyntheticOptions so;
  so.rate_hz = truth.rate_hz;
  so.static_samples = a.samples_per_pose;
  so.gravity_mps2 = truth.gravity_mps2;
  so.accel_sigma = truth.noise_density[0] * std::sqrt(truth.rate_hz);
  so.gyro_sigma = truth.noise_density[1] * std::sqrt(truth.rate_hz);
  so.round_to_counts = !TruthIsSi(truth);
  so.even_odd_split = a.even_odd;
  const std::array<std::optional<Eigen::Matrix3d>, 2> noise = {CrbSampleCov(truth, Sensor::kAccel),
                                                               CrbSampleCov(truth, Sensor::kGyro)};
  // The bound at the truth, on the noise-free samples of the same motions.
  testing::SyntheticOptions clean = so;
  clean.accel_sigma.setZero();
  clean.gyro_sigma.setZero();
  clean.round_to_counts = false;
  const testing::SyntheticPlateau ref = SimulateReferenceFree(accel, gyro, orient, clean, 0);
  std::vector<Eigen::Vector3d> up_gauge;
  for (const auto& u : ref.up) up_gauge.push_back(gauge * u);
  const ReferenceFreeBound bound =
      ReferenceFreeCramerRao(want[0], want[1], ref.data, up_gauge, {*noise[0], *noise[1]});

  const auto nominal = Nominals(chip);
  std::array<Stats, 2> stats;
  int failures = 0;
  double fit_s = 0;
  size_t motion_samples = 0;
  for (const auto& m : ref.data.motions) motion_samples += m.intervals.dt_s.size() + 1;
  const auto t0 = std::chrono::steady_clock::now();
  for (int t = 0; t < a.trials; ++t) {
    const testing::SyntheticPlateau sim =
        SimulateReferenceFree(accel, gyro, orient, so, SimMixSeed(a.seed, t));
    const auto f0 = std::chrono::steady_clock::now();
    ReferenceFreeOptions rfo;
    rfo.joint = a.joint;
    const ReferenceFreeResult r =
        FitReferenceFree(StaticFitOptions{}, rfo, sim.data, nominal, noise);
    fit_s += Seconds(f0);
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      if (!r.fit[si].converged) ++failures;
      stats[si].Add(r.fit[si].params - want[si].ToVector(), r.fit[si].covariance);
    }
  }
  std::printf(
      "\n### Reference-free (%s): %d plateaus, %d static poses x %d samples, %zu motion "
      "samples, %s split\n",
      a.joint ? "joint refinement" : "sequential", a.trials, static_cast<int>(orient.size()),
      a.samples_per_pose, motion_samples, a.even_odd ? "even/odd (14/13)" : "all");
  std::printf(
      "\nfit time %.2f ms per plateau (both sensors), %.1f s total with simulation; "
      "%d fits not converged\n",
      1e3 * fit_s / a.trials, Seconds(t0), failures);
  const std::vector<int> fixed(kAccelGaugeFixed.begin(), kAccelGaugeFixed.end());
  Verdict v = PrintTable("Reference-free (bound: accelerometer data, attitudes eliminated)",
                         Sensor::kAccel, stats[0], want[0].ToVector(), bound.accel, fixed);
  const Verdict w = PrintTable(
      "Reference-free (bound: all data, attitudes and accelerometer parameters eliminated)",
      Sensor::kGyro, stats[1], want[1].ToVector(), bound.gyro, {});
  std::printf("\naccelerometer against the joint bound (motions also inform its shape):\n");
  std::printf("| parameter | RMS / joint CRB |\n|---|---|\n");
  for (int i : AccelGaugeFree()) {
    std::printf("| %s | %.3f |\n", ParamNames()[i],
                std::sqrt(stats[0].sum_sq[i] / stats[0].n) / std::sqrt(bound.accel_joint(i, i)));
  }
  // Against the joint bound with the test statics' norms held out (the
  // statics held out for testing enter through their direction only).
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const ParamMatrix& full = s == Sensor::kAccel ? bound.accel_joint : bound.gyro;
    const ParamMatrix& split =
        s == Sensor::kAccel ? bound.accel_joint_split : bound.gyro_joint_split;
    std::printf("\n%s against the joint bounds (all data; test statics' norms held out):\n",
                SensorName(s));
    std::printf(
        "| parameter | RMS error | joint CRB std | RMS / joint CRB | split joint CRB std | RMS / "
        "split joint CRB |\n|---|---|---|---|---|---|\n");
    for (int i = 0; i < kNumParams; ++i) {
      if (full(i, i) <= 0) continue;
      const double rms = std::sqrt(stats[si].sum_sq[i] / stats[si].n);
      std::printf("| %s | %.4g | %.4g | %.3f | %.4g | %.3f |\n", ParamNames()[i], rms,
                  std::sqrt(full(i, i)), rms / std::sqrt(full(i, i)), std::sqrt(split(i, i)),
                  rms / std::sqrt(split(i, i)));
    }
  }
  v.worst_rms_over_crb = std::max(v.worst_rms_over_crb, w.worst_rms_over_crb);
  v.worst_reported_off = std::max(v.worst_reported_off, w.worst_reported_off);
  return v;
}

}  // namespace
}  // namespace chambercal

int main(int argc, char** argv) {
  using namespace chambercal;
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "fit_montecarlo: %s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--trials") {
      a.trials = std::atoi(next().c_str());
    } else if (arg == "--mode") {
      a.mode = next();
    } else if (arg == "--seed") {
      a.seed = std::strtoull(next().c_str(), nullptr, 10);
    } else if (arg == "--samples-per-pose") {
      a.samples_per_pose = std::atoi(next().c_str());
    } else if (arg == "--split") {
      a.even_odd = next() != "all";
    } else if (arg == "--check") {
      a.check = true;
    } else if (arg == "--joint") {
      a.joint = next() == "on";
    } else {
      std::fprintf(
          stderr,
          "usage: fit_montecarlo [--trials N] [--mode known|reference-free|both] "
          "[--seed S] [--samples-per-pose N] [--split even-odd|all] [--joint on|off] [--check]\n");
      return 2;
    }
  }
  if (a.trials < 2 || a.samples_per_pose < 2 ||
      (a.mode != "known" && a.mode != "reference-free" && a.mode != "both")) {
    std::fprintf(stderr, "fit_montecarlo: bad arguments\n");
    return 2;
  }
  const ChipModel chip = Adxl345Itg3200();
  const TruthArtifact truth = DrawTruth(chip, a.seed, false, kStandardGravity, 100.0);
  std::printf("## Monte-Carlo: ADXL345 + ITG-3200 unit (seed %llu) at 25 degC, 100 Hz\n",
              static_cast<unsigned long long>(a.seed));
  std::printf(
      "\nnoise per sample: accel %.3f counts, gyro %.3f counts (+ 1/12 count^2 "
      "rounding in the bound)\n",
      truth.noise_density[0][0] * std::sqrt(truth.rate_hz),
      truth.noise_density[1][0] * std::sqrt(truth.rate_hz));
  bool ok = true;
  if (a.mode != "reference-free") {
    const Verdict v = RunKnown(a, truth, chip);
    ok = v.worst_rms_over_crb <= 1.10 && v.worst_reported_off <= 0.10;
    std::printf("\nknown orientation: %s (RMS/CRB <= 1.10 and reported std within 10 %%)\n",
                ok ? "PASS" : "FAIL");
  }
  if (a.mode != "known") {
    const Verdict v = RunReferenceFree(a, truth, chip);
    std::printf("\nreference-free: worst RMS/CRB %.3f, worst |reported/empirical - 1| %.3f\n",
                v.worst_rms_over_crb, v.worst_reported_off);
  }
  return a.check && !ok ? 1 : 0;
}
