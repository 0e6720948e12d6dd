// Shared helpers of the thermal tests and benchmarks: simulated sweeps with
// cubic truth (datasets/simulator.h fast path) and their per-plateau fits.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "core/artifacts.h"
#include "datasets/random.h"
#include "datasets/simulator.h"
#include "datasets/unit_model.h"
#include "fit/fit_stage.h"

namespace chambercal::testing {

// Ten plateaus from -40 to 85 degC, the chamber range of the default sweep.
inline std::vector<double> TenPlateaus() {
  std::vector<double> t;
  for (int i = 0; i < 10; ++i) t.push_back(-40 + 125.0 * i / 9);
  return t;
}

struct Sweep {
  TruthArtifact truth;
  PlateausArtifact plateaus;
};

// One ADXL345 + ITG-3200 unit (unit_seed) measured at `temps_c` with the
// default 27-pose plan, `samples_per_pose` samples per pose (100 Hz), noise
// seed `noise_seed`. Counts output, standard gravity.
inline Sweep SimulateSweep(uint64_t unit_seed, uint64_t noise_seed,
                           const std::vector<double>& temps_c, int samples_per_pose) {
  Sweep s;
  s.truth = DrawTruth(Adxl345Itg3200(), unit_seed, false, kStandardGravity, 100.0);
  s.plateaus = SimulatePlateaus(&s.truth, DefaultPosePlan(100.0), temps_c, samples_per_pose,
                                noise_seed, "sim-" + std::to_string(unit_seed));
  return s;
}

// The true polynomial order of every parameter of a truth: its highest
// non-zero power.
inline std::array<std::array<int, kNumParams>, 2> TrueOrders(const TruthArtifact& truth) {
  std::array<std::array<int, kNumParams>, 2> o{};
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      for (int k = 0; k < 4; ++k) {
        if (truth.coeffs[s][i][k] != 0) o[s][i] = k;
      }
    }
  }
  return o;
}

// Per-plateau fits as the fit stage makes them (even/odd split by default).
inline FitArtifact FitSweep(const PlateausArtifact& p,
                            FitStageOptions::Split split = FitStageOptions::Split::kEvenOdd) {
  FitStageOptions o;
  o.split = split;
  return FitPlateaus(o, p, nullptr);
}

}  // namespace chambercal::testing

#include <Eigen/Core>
#include <cmath>

#include "thermal/evaluation.h"

namespace chambercal::testing {

// As SimulateSweep, but the sensor temperature drifts linearly through each
// plateau's tumble by `drift_c` (pose j of 27 at T_p + drift_c (j/26 - 1/2)),
// as when the tumble starts before the unit has settled. Each pose is drawn
// at its own temperature.
inline Sweep SimulateDriftSweep(uint64_t unit_seed, uint64_t noise_seed,
                                const std::vector<double>& temps_c, int samples_per_pose,
                                double drift_c) {
  Sweep s = SimulateSweep(unit_seed, noise_seed, temps_c, samples_per_pose);
  const PosePlan plan = DefaultPosePlan(100.0);
  for (size_t p = 0; p < s.plateaus.plateaus.size(); ++p) {
    Plateau& pl = s.plateaus.plateaus[p];
    double sum = 0, lo = 1e300, hi = -1e300;
    for (size_t j = 0; j < plan.poses.size(); ++j) {
      const double t =
          temps_c[p] + drift_c * (static_cast<double>(j) / (plan.poses.size() - 1) - 0.5);
      PosePlan one;
      one.poses = {plan.poses[j]};
      PoseStats st = SimulatePoseStats(s.truth, one, t, samples_per_pose,
                                       SimMixSeed(noise_seed, 1000 * p + j))[0];
      st.t_start_s = pl.poses[j].t_start_s;
      st.t_end_s = pl.poses[j].t_end_s;
      pl.poses[j] = st;
      sum += t;
      lo = std::min(lo, t);
      hi = std::max(hi, t);
    }
    pl.temp_c = sum / plan.poses.size();
    pl.temp_min_c = lo;
    pl.temp_max_c = hi;
    s.truth.plateaus[p].temp_c = pl.temp_c;
  }
  return s;
}

// Monte-Carlo curves of one sensor: at each grid temperature, the RMS over
// draws and the representative inputs of the compensated error and of the
// model's propagated 1-sigma band, per axis.
struct CurveAccumulator {
  std::vector<double> temp_c;
  std::vector<Eigen::Vector3d> e2, s2;
  // Per temperature and input: sum of the errors over draws, for the mean
  // (bias) and the spread over noise seeds.
  std::vector<std::vector<Eigen::Vector3d>> e1;
  double count = 0;  // draws x inputs
  double draws = 0;

  void Add(const AccuracyCurve& c) {
    if (temp_c.empty()) {
      temp_c = c.temp_c;
      e2.assign(temp_c.size(), Eigen::Vector3d::Zero());
      s2 = e2;
      e1.assign(temp_c.size(),
                std::vector<Eigen::Vector3d>(c.inputs.size(), Eigen::Vector3d::Zero()));
    }
    for (size_t t = 0; t < temp_c.size(); ++t) {
      for (size_t i = 0; i < c.inputs.size(); ++i) {
        e2[t] += c.error[t][i].cwiseAbs2();
        s2[t] += c.sigma[t][i].cwiseAbs2();
        e1[t][i] += c.error[t][i];
      }
    }
    count += static_cast<double>(c.inputs.size());
    draws += 1;
  }
  // The error the noise alone causes at temperature t: the spread of the
  // error over the draws (its RMS about the per-input mean), RMS over inputs.
  Eigen::Vector3d Spread(size_t t) const {
    Eigen::Vector3d m2 = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& s : e1[t]) m2 += (s / draws).cwiseAbs2();
    const Eigen::Vector3d var =
        (e2[t] / count - m2 / static_cast<double>(e1[t].size())) * draws / (draws - 1);
    return var.cwiseMax(0).cwiseSqrt();
  }
  Eigen::Vector3d MaxSpread() const {
    Eigen::Vector3d r = Eigen::Vector3d::Zero();
    for (size_t t = 0; t < temp_c.size(); ++t) r = r.cwiseMax(Spread(t));
    return r;
  }
  Eigen::Vector3d RmsSpread() const {
    Eigen::Vector3d r = Eigen::Vector3d::Zero();
    for (size_t t = 0; t < temp_c.size(); ++t) r += Spread(t).cwiseAbs2();
    return (r / static_cast<double>(temp_c.size())).cwiseSqrt();
  }
  Eigen::Vector3d Error(size_t t) const { return (e2[t] / count).cwiseSqrt(); }
  Eigen::Vector3d Band(size_t t) const { return (s2[t] / count).cwiseSqrt(); }
  // Over the temperature grid, per axis.
  Eigen::Vector3d MaxError() const { return Reduce(true, true); }
  Eigen::Vector3d RmsError() const { return Reduce(true, false); }
  Eigen::Vector3d MaxBand() const { return Reduce(false, true); }
  Eigen::Vector3d RmsBand() const { return Reduce(false, false); }
  Eigen::Vector3d MaxRatio() const {
    Eigen::Vector3d m = Eigen::Vector3d::Zero();
    for (size_t t = 0; t < temp_c.size(); ++t) m = m.cwiseMax(Error(t).cwiseQuotient(Band(t)));
    return m;
  }

 private:
  Eigen::Vector3d Reduce(bool error, bool max) const {
    Eigen::Vector3d r = Eigen::Vector3d::Zero();
    for (size_t t = 0; t < temp_c.size(); ++t) {
      const Eigen::Vector3d v = error ? Error(t) : Band(t);
      r = max ? r.cwiseMax(v) : Eigen::Vector3d(r + v.cwiseAbs2());
    }
    return max ? r : Eigen::Vector3d((r / static_cast<double>(temp_c.size())).cwiseSqrt());
  }
};

}  // namespace chambercal::testing
