// Study of the reported uncertainty on whole simulated sweeps: each trial
// simulates a chamber sweep of one fixed ADXL345 + ITG-3200 unit (new noise
// per trial), ingests the log as the CLI does and fits every plateau. The
// errors are taken against the truth at each plateau's temperature (in the
// accelerometer's gauge frame in reference-free mode), so the sweep's own
// effects enter: rate-table spins in the motions, the temperature drifting
// during the tumble, the intervals the detector finds.
//
// For every parameter: RMS of error / reported sigma (1 for an honest
// sigma), the reported sigma over the empirical spread (RMS error), and the
// pose residuals flagged as outliers against the number the flag's
// threshold allows on clean data.
//
//   sweep_study [--trials N] [--seed S] [--mode known|reference-free]
//               [--joint on|off] [--si] [--plateaus A,B,...] [--check]
//               [--static-max-rate-dps X] [--variance-floor V]
//               [--lever-arm-m X,Y,Z] [--fit-lever-arm auto|estimate|exclude|ignore]
//               [--g-sensitivity-dps-per-g X] [--no-fit-g-sensitivity]
//
// --lever-arm-m puts the simulated IMU at r [m] from the rate table's axis;
// --fit-lever-arm is the fit's --lever-arm. The tables then also give the
// RMS error over the Cramer-Rao bound's sigma per parameter and the lever
// arm's RMS(error / reported sigma) per component. The bound uses the
// pooled noise of each plateau's poses (the simulated unit's own noise).
//
// --g-sensitivity-dps-per-g gives the simulated gyroscope a diagonal
// g-sensitivity of X (deg/s)/g (input-referred, as `simulate`);
// --no-fit-g-sensitivity is the fit's --no-g-sensitivity. The gyro table
// then also gives K_g's RMS(error / reported sigma) per entry, against the
// output-referred truth K inv(T) K_g,in.
//
// --check exits 1 when any parameter's reported / empirical is outside
// [0.8, 1.25] (the +-20 % of an honest sigma). With N trials of P plateaus,
// RMS(z) of an honest sigma has a relative standard error of about
// 1 / sqrt(2 N P): 4.5 % at the default 50 x 5.
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "core/gravity.h"
#include "core/profile.h"
#include "datasets/random.h"
#include "datasets/simulator.h"
#include "fit/fit_stage.h"
#include "fit/reference_free.h"
#include "ingest/ingest.h"

namespace chambercal {
namespace {

struct Args {
  int trials = 50;
  uint64_t seed = 1;
  bool reference_free = true;
  bool joint = ReferenceFreeOptions{}.joint;
  bool si = false;
  std::vector<double> plateaus = {-20, 0, 20, 40, 60};
  bool check = false;
  // Ingest's and the fit's settings; negative: their defaults. For the
  // "before" rows: --static-max-rate-dps 0 (spins read as static) and
  // --variance-floor 0.0833 (one count, whatever the unit).
  double static_max_rate_dps = -1;
  double variance_floor = -1;
  Eigen::Vector3d lever_arm_m = Eigen::Vector3d::Zero();
  StaticFitOptions::LeverArm fit_lever_arm = StaticFitOptions::LeverArm::kAuto;
  double g_sensitivity_dps_per_g = 0;
  bool fit_g_sensitivity = true;
};

// Per-parameter sums over trials and plateaus.
struct Sums {
  ParamVector z2 = ParamVector::Zero(), err2 = ParamVector::Zero(), var = ParamVector::Zero();
  ParamVector crb = ParamVector::Zero();
  ParamVector n = ParamVector::Zero();
  // Lever arm (accelerometer fits that estimated it): sum of (error / sigma)^2.
  Eigen::Vector3d lever_z2 = Eigen::Vector3d::Zero();
  int lever_fits = 0;
  // K_g (gyroscope fits that estimated it): sum of (error / sigma)^2.
  Eigen::Matrix<double, kNumGSensitivity, 1> g_z2 =
      Eigen::Matrix<double, kNumGSensitivity, 1>::Zero();
  int g_fits = 0;
  long long residuals = 0, outliers = 0;
  int fits = 0, inconsistent = 0;  // the consistency gate
};

// `k_g`: the true g-sensitivity in output units (gyroscope).
void Accumulate(const SensorFit& fit, const SensorParams& want, const Eigen::Vector3d& lever_m,
                const Eigen::Matrix3d& k_g, Sums* s) {
  const ParamVector err = fit.params - want.ToVector();
  for (int i = 0; i < kNumParams; ++i) {
    const double var = fit.covariance(i, i);
    if (!(var > 0)) continue;  // gauge-fixed
    s->z2[i] += err[i] * err[i] / var;
    s->err2[i] += err[i] * err[i];
    s->var[i] += var;
    s->crb[i] += fit.crb(i, i);
    s->n[i] += 1;
  }
  if (fit.lever_arm.use == LeverArmUse::kEstimated) {
    const Eigen::Vector3d e = fit.lever_arm.r_m - lever_m;
    s->lever_z2 += e.cwiseAbs2().cwiseQuotient(fit.lever_arm.covariance.diagonal());
    ++s->lever_fits;
  }
  if (fit.g_sensitivity.use == GSensitivityUse::kEstimated) {
    for (int i = 0; i < kNumGSensitivity; ++i) {
      const double e = fit.g_sensitivity.k_g(i / 3, i % 3) - k_g(i / 3, i % 3);
      s->g_z2[i] += e * e / fit.g_sensitivity.covariance(i, i);
    }
    ++s->g_fits;
  }
  ++s->fits;
  s->inconsistent += fit.status == kStatusInconsistent ? 1 : 0;
  for (const PoseResidual& r : fit.residuals) {
    ++s->residuals;
    s->outliers += r.outlier ? 1 : 0;
  }
}

// One sweep: simulate, ingest, fit; adds each plateau's errors to sums.
void RunTrial(const Args& a, const SimulateOptions& base, const FitStageOptions& fo,
              const std::string& dir, int trial, std::array<Sums, 2>* sums, int* fits_bad) {
  SimulateOptions so = base;
  so.seed = SimMixSeed(a.seed, static_cast<uint64_t>(trial));
  Simulate(so, dir);
  ingest::IngestOptions io;
  if (a.static_max_rate_dps >= 0) io.max_static_rate_dps = a.static_max_rate_dps;
  ingest::IngestStageSummary isum;
  const PlateausArtifact plateaus =
      ingest::Ingest(io, {dir + "/log.csv"}, a.reference_free ? "" : dir + "/plan.csv", &isum);
  FitStageSummary fsum;
  const FitArtifact fit = FitPlateaus(fo, plateaus, &fsum);
  *fits_bad += fsum.not_converged;
  for (size_t p = 0; p < fit.plateaus.size(); ++p) {
    const double temp = plateaus.plateaus[p].temp_c;
    SensorParams want[2] = {so.truth->Evaluate(Sensor::kAccel, temp),
                            so.truth->Evaluate(Sensor::kGyro, temp)};
    if (a.reference_free) {
      const Eigen::Matrix3d gauge = AccelGaugeFromPlatform(want[0]);
      for (auto& w : want) w = InFrame(w, gauge);
    }
    const Eigen::Matrix3d k_g = want[1].M() * so.g_sensitivity;  // output-referred
    for (int si = 0; si < 2; ++si) {
      Accumulate(fit.plateaus[p].sensor[si], want[si], a.lever_arm_m, k_g, &(*sums)[si]);
    }
  }
}

// Prints one sensor's table; returns the worst |log(reported / empirical)|.
double PrintSensor(Sensor s, const Sums& st, double outlier_threshold) {
  std::printf("\n#### %s\n\n", SensorName(s));
  std::printf(
      "| parameter | fits | RMS(error / reported sigma) | reported / empirical | RMS error / "
      "CRB sigma | RMS reported sigma |\n");
  std::printf("|---|---|---|---|---|---|\n");
  double worst = 0;
  for (int i = 0; i < kNumParams; ++i) {
    if (st.n[i] == 0) continue;
    const double rms_z = std::sqrt(st.z2[i] / st.n[i]);
    const double ratio = std::sqrt(st.var[i] / st.err2[i]);
    worst = std::max(worst, std::abs(std::log(ratio)));
    std::printf("| %s | %.0f | %.3f | %.3f | %.3f | %.4g |\n", ParamNames()[i], st.n[i], rms_z,
                ratio, std::sqrt(st.err2[i] / st.crb[i]), std::sqrt(st.var[i] / st.n[i]));
  }
  if (st.g_fits > 0) {
    std::printf("\ng-sensitivity: %d fits estimated it; RMS(error / reported sigma)", st.g_fits);
    for (int i = 0; i < kNumGSensitivity; ++i) {
      std::printf(" %s %.3f", GSensitivityNames()[i], std::sqrt(st.g_z2[i] / st.g_fits));
    }
    std::printf("\n");
  }
  if (st.lever_fits > 0) {
    const Eigen::Vector3d z = (st.lever_z2 / st.lever_fits).cwiseSqrt();
    std::printf("\nlever arm: %d fits estimated it; RMS(error / reported sigma) x %.3f y %.3f "
                "z %.3f\n", st.lever_fits, z.x(), z.y(), z.z());
  }
  // A clean residual of d components exceeds the threshold t (in sigmas)
  // with P(chi2_d > d t^2), at most the two-sided normal tail at t (d = 1).
  const double p = std::erfc(outlier_threshold / std::sqrt(2.0));
  std::printf("\noutlier flags: %lld of %lld pose residuals (clean data: at most %.2g expected)\n",
              st.outliers, st.residuals, p * static_cast<double>(st.residuals));
  std::printf("consistency gate: %d of %d fits inconsistent (clean data: 1e-6 per fit)\n",
              st.inconsistent, st.fits);
  return worst;
}

std::vector<double> ParseList(const std::string& text) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(std::stod(item));
  return out;
}

bool ParseArgs(int argc, char** argv, Args* a) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const bool has_value = i + 1 < argc;
    if (arg == "--trials" && has_value) {
      a->trials = std::atoi(argv[++i]);
    } else if (arg == "--seed" && has_value) {
      a->seed = std::strtoull(argv[++i], nullptr, 10);
    } else if (arg == "--mode" && has_value) {
      a->reference_free = std::string(argv[++i]) != "known";
    } else if (arg == "--joint" && has_value) {
      a->joint = std::string(argv[++i]) == "on";
    } else if (arg == "--plateaus" && has_value) {
      a->plateaus = ParseList(argv[++i]);
    } else if (arg == "--static-max-rate-dps" && has_value) {
      a->static_max_rate_dps = std::atof(argv[++i]);
    } else if (arg == "--variance-floor" && has_value) {
      a->variance_floor = std::atof(argv[++i]);
    } else if (arg == "--si") {
      a->si = true;
    } else if (arg == "--lever-arm-m" && i + 1 < argc) {
      const std::vector<double> r = ParseList(argv[++i]);
      if (r.size() != 3) return false;
      a->lever_arm_m = Eigen::Vector3d(r[0], r[1], r[2]);
    } else if (arg == "--fit-lever-arm" && i + 1 < argc) {
      const std::string v = argv[++i];
      using L = StaticFitOptions::LeverArm;
      a->fit_lever_arm = v == "ignore" ? L::kIgnore
                         : v == "exclude" ? L::kExclude
                         : v == "estimate" ? L::kEstimate
                                           : L::kAuto;
    } else if (arg == "--g-sensitivity-dps-per-g" && has_value) {
      a->g_sensitivity_dps_per_g = std::atof(argv[++i]);
    } else if (arg == "--no-fit-g-sensitivity") {
      a->fit_g_sensitivity = false;
    } else if (arg == "--check") {
      a->check = true;
    } else {
      return false;
    }
  }
  return a->trials >= 2 && !a->plateaus.empty();
}

}  // namespace
}  // namespace chambercal

int main(int argc, char** argv) {
  using namespace chambercal;
  Args a;
  if (!ParseArgs(argc, argv, &a)) {
    std::fprintf(stderr,
                 "usage: sweep_study [--trials N] [--seed S] [--mode known|reference-free] "
                 "[--joint on|off] [--si] [--plateaus A,B,...] [--check] "
                 "[--static-max-rate-dps X] [--variance-floor V] [--lever-arm-m X,Y,Z] "
                 "[--fit-lever-arm auto|estimate|exclude|ignore] "
                 "[--g-sensitivity-dps-per-g X] [--no-fit-g-sensitivity]\n");
    return 2;
  }
  SimulateOptions so;
  so.seed = a.seed;
  so.si_units = a.si;
  so.pose_column = !a.reference_free;
  so.chamber.setpoints_c = a.plateaus;
  so.lever_arm_m = a.lever_arm_m;
  constexpr double kRadPerSPerDegPerSPerG = 3.14159265358979323846 / 180 / kStandardGravity;
  so.g_sensitivity =
      Eigen::Matrix3d::Identity() * (a.g_sensitivity_dps_per_g * kRadPerSPerDegPerSPerG);
  so.truth = UnitTruth(so);

  FitStageOptions fo;
  fo.mode = a.reference_free ? FitStageOptions::Mode::kReferenceFree
                             : FitStageOptions::Mode::kKnownOrientation;
  fo.split = FitStageOptions::Split::kAll;
  fo.reference_free.joint = a.joint;
  fo.estimator.lever_arm = a.fit_lever_arm;
  if (!a.fit_g_sensitivity) fo.estimator.g_sensitivity = StaticFitOptions::GSensitivity::kOff;
  const SensorProfile profile = LoadProfile("adxl345_itg3200", DefaultProfilesDir());
  const std::array<double, 2> unit_per_si =
      a.si ? std::array<double, 2>{1.0, 1.0} : std::array<double, 2>{0.0, 0.0};
  SetFromProfile(profile, unit_per_si, so.rate_hz, 5, &fo);
  if (a.variance_floor >= 0) fo.variance_floor = {a.variance_floor, a.variance_floor};
  // The Cramer-Rao bound from the plateaus' own (pooled) noise: the simulated
  // unit's noise, not the profile's typical one.
  fo.noise_sample_cov = {};

  char tmpl[] = "/tmp/sweep_study.XXXXXX";
  const char* dir = mkdtemp(tmpl);
  if (dir == nullptr) return 2;
  std::array<Sums, 2> sums;
  int fits_bad = 0;
  try {
    for (int t = 0; t < a.trials; ++t) RunTrial(a, so, fo, dir, t, &sums, &fits_bad);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sweep_study: %s\n", e.what());
    std::filesystem::remove_all(dir);
    return 2;
  }
  std::filesystem::remove_all(dir);
  std::printf("## Sweep study: %s%s, %s outputs, %d sweeps x %zu plateaus (unit seed %llu)\n",
              a.reference_free ? "reference-free" : "known orientation",
              a.reference_free ? (a.joint ? " (joint)" : " (sequential)") : "",
              a.si ? "SI" : "count", a.trials, a.plateaus.size(),
              static_cast<unsigned long long>(a.seed));
  std::printf("\n%d fits not converged\n", fits_bad);
  const double thr = fo.estimator.robust.outlier_threshold_sigma;
  const double worst_accel = PrintSensor(Sensor::kAccel, sums[0], thr);
  const double worst = std::max(worst_accel, PrintSensor(Sensor::kGyro, sums[1], thr));
  const bool ok = worst <= std::log(1.25) && fits_bad == 0;
  std::printf("\nworst reported / empirical off by a factor %.3f: %s\n", std::exp(worst),
              ok ? "within 20 %" : "NOT within 20 %");
  return a.check && !ok ? 1 : 0;
}
