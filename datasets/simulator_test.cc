#include "datasets/simulator.h"

#include <gtest/gtest.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text_util.h"
#include "datasets/log_writer.h"
#include "datasets/random.h"
#include "tests/temp_dir.h"

namespace chambercal {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

using testing::TempDir;

// A short sweep: two plateaus, fast ramp, short soak. Still exercises every
// phase (ramp, soak, noise interval, tumble, tail).
SimulateOptions SmallOptions() {
  SimulateOptions o;
  o.seed = 7;
  o.rate_hz = 50;
  o.chamber.setpoints_c = {10, 40};
  o.chamber.ramp_c_per_min = 15;
  o.chamber.sensor_lag_s = 20;
  o.chamber.self_heating_tau_s = 30;
  o.chamber.min_soak_s = 10;
  o.noise_interval_s = 10;
  o.fixture.hold_s = 2;
  o.tail_s = 1;
  return o;
}

std::string Gunzip(const std::string& gz) {
  z_stream zs{};
  EXPECT_EQ(inflateInit2(&zs, 15 + 16), Z_OK);
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(gz.data()));
  zs.avail_in = static_cast<uInt>(gz.size());
  std::string out;
  char buf[1 << 16];
  int rc;
  do {
    zs.next_out = reinterpret_cast<Bytef*>(buf);
    zs.avail_out = sizeof(buf);
    rc = inflate(&zs, Z_NO_FLUSH);
    EXPECT_TRUE(rc == Z_OK || rc == Z_STREAM_END) << rc;
    out.append(buf, sizeof(buf) - zs.avail_out);
  } while (rc == Z_OK);
  inflateEnd(&zs);
  return out;
}

// Expected per-sample noise variance of an output after rounding to integer
// counts: sigma^2 + 1/12 (Sheppard's correction; exact to within
// ~exp(-2 pi^2 sigma^2) relative, i.e. < 1e-4 for sigma >= 0.5 counts, which
// holds for every axis at >= 50 Hz: accel x/y 0.074 counts/sqrt(Hz) * sqrt(50)
// = 0.52 counts).
double OutputVariance(double sigma, bool rounded) {
  return sigma * sigma + (rounded ? 1.0 / 12.0 : 0.0);
}

// ------------------------------------------------------------------ random
TEST(SimRng, UniformIsTheEngineOutputAndNormalsHaveUnitMoments) {
  SimRng a(42, 3), b(42, 3), c(43, 3);
  std::mt19937_64 engine(SimMixSeed(42, 3));
  for (int i = 0; i < 10; ++i) {
    const uint64_t x = a.NextU64();
    EXPECT_EQ(x, engine());
    EXPECT_EQ(x, b.NextU64());
    EXPECT_NE(x, c.NextU64());
  }
  SimRng r(1);
  const int n = 400000;
  double sum = 0, sum_sq = 0, sum_4 = 0;
  for (int i = 0; i < n; ++i) {
    const double z = r.Normal();
    sum += z;
    sum_sq += z * z;
    sum_4 += z * z * z * z;
  }
  const double mean = sum / n, var = sum_sq / n - mean * mean;
  // 5-sigma bounds: sd(mean) = 1/sqrt(n), sd(var) = sqrt(2/n), sd(m4) = sqrt(96/n).
  EXPECT_NEAR(mean, 0.0, 5.0 / std::sqrt(n));
  EXPECT_NEAR(var, 1.0, 5.0 * std::sqrt(2.0 / n));
  EXPECT_NEAR(sum_4 / n, 3.0, 5.0 * std::sqrt(96.0 / n));
}

// ------------------------------------------------------------------ units
TEST(UnitModel, CoefficientsAreWithinTheStatedRanges) {
  const ChipModel chip = Adxl345Itg3200();
  for (bool si : {false, true}) {
    for (uint64_t seed = 0; seed < 200; ++seed) {
      const TruthArtifact t = DrawTruth(chip, seed, si, 9.81, 100);
      for (Sensor s : kSensors) {
        const int si_ = static_cast<int>(s);
        EXPECT_EQ(t.units[si_], OutputUnitName(s, si));
        for (int p = 0; p < kNumParams; ++p) {
          const double scale = CoeffScale(chip.sensor[si_], p, si);
          for (int c = 0; c < 4; ++c) {
            const CoeffRange& r = chip.sensor[si_].coeffs[p][c];
            const double dev = std::abs(t.coeffs[si_][p][c] / scale - r.center);
            // Relative 1e-12 slack for the scale round trip.
            const double slack = 1e-12 * (std::abs(r.center) + r.max_abs);
            EXPECT_LE(dev, r.max_abs + slack) << SensorName(s) << " " << ParamNames()[p] << c;
            EXPECT_GE(dev, r.min_abs - slack) << SensorName(s) << " " << ParamNames()[p] << c;
          }
        }
      }
    }
  }
  // The datasheet magnitudes, in the units the truth is written in.
  const TruthArtifact t = DrawTruth(chip, 3, false, 9.81, 100);
  for (int i = 0; i < 3; ++i) {
    const auto& ka = t.coeffs[0][kKx + i];
    EXPECT_NEAR(ka[0], 256.0 / 9.80665, 0.01 * 256.0 / 9.80665 + 1e-12);  // 256 LSB/g ±1 %
    const auto& kg = t.coeffs[1][kKx + i];
    EXPECT_NEAR(kg[0], 14.375 / kDeg, 0.02 * 14.375 / kDeg + 1e-9);  // 14.375 LSB/(°/s) ±2 %
    // Gyro zero-rate offset curvature is visible: the quadratic and cubic
    // terms each move the offset by >= 0.2 °/s between 25 and 85 °C.
    const auto& bg = t.coeffs[1][kBx + i];
    const double counts_per_dps = 14.375 * (kg[0] / (14.375 / kDeg));
    EXPECT_GE(std::abs(bg[2]) * 60 * 60 / counts_per_dps, 0.2 * 0.97);
    EXPECT_GE(std::abs(bg[3]) * 60 * 60 * 60 / counts_per_dps, 0.2 * 0.97);
    // Noise: 290/430 µg/√Hz and 0.03 (°/s)/√Hz in counts/√Hz (nominal K).
    const double mg = 256.0 / 1000.0;  // counts per mg
    EXPECT_NEAR(t.noise_density[0][i], (i < 2 ? 0.29 : 0.43) * mg, 1e-12);
    EXPECT_NEAR(t.noise_density[1][i], 0.03 * 14.375, 1e-12);
  }
  // Same seed, same unit; another seed, another unit.
  EXPECT_EQ(FormatTruth(DrawTruth(chip, 5, false, 9.81, 100)),
            FormatTruth(DrawTruth(chip, 5, false, 9.81, 100)));
  EXPECT_NE(FormatTruth(DrawTruth(chip, 5, false, 9.81, 100)),
            FormatTruth(DrawTruth(chip, 6, false, 9.81, 100)));
}

// ------------------------------------------------------------------ motion
TEST(FixtureMotion, GyroscopeRateIntegratesToTheAccelerometerDirection) {
  SimulateOptions o = SmallOptions();
  o.rate_hz = 200;
  o.chamber.setpoints_c = {25};
  o.noise_interval_s = 0;
  const PosePlan plan = DefaultPosePlan(o.rate_table_dps);
  // Integrating d(up)/dt = -omega x up with the trapezoidal rule: every move
  // turns about a fixed axis, so the only error is the quadrature error of the
  // turned angle. Within a move of angle A over n samples it is at most
  // (1/n)^2 / 12 * max|d^2 s/du^2| * A = 5.77 A / (12 n^2) (Euler-Maclaurin;
  // 5.77 = max of 60 u (1-u) (1-2u)); at the end of a move it vanishes to
  // O(n^-4) because ds/du has zero slope at both ends.
  double bound_moving = 0;
  for (const FixtureSegment& seg :
       BuildTumble(plan, o.fixture, o.rate_hz, Eigen::Vector3d::UnitZ())) {
    if (seg.kind == FixtureSegment::kRotate) {
      const double n = static_cast<double>(seg.samples);
      bound_moving = std::max(bound_moving, 5.774 * seg.phi.norm() / (12 * n * n));
    }
  }
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d omega_prev = Eigen::Vector3d::Zero();
  double max_err_moving = 0, max_err_settled = 0;
  std::set<int> seen;
  long long moving = 0, spinning_settled = 0;
  SimulateRows(o, nullptr, [&](const SimRow& r) {
    const Eigen::Vector3d a_dir = r.s_true[0] / o.gravity_mps2;
    const Eigen::Vector3d& omega = r.s_true[1];
    if (r.index > 0) up = RotateVector(-0.5 * (omega + omega_prev) / o.rate_hz, up);
    omega_prev = omega;
    const double err = (up - a_dir).norm();
    if (r.pose >= 0) {
      max_err_settled = std::max(max_err_settled, err);
      seen.insert(r.pose);
      const Pose& p = plan.poses[plan.Find(r.pose)];
      EXPECT_LT((a_dir - p.up).norm(), 1e-12) << r.t_s;
      EXPECT_LT((omega - p.rate_dps * kDeg).norm(), 1e-12) << r.t_s;
      if (!p.IsStatic()) ++spinning_settled;
    } else {
      max_err_moving = std::max(max_err_moving, err);
      if (omega.norm() > 0) ++moving;
    }
  });
  // 10 % above the leading error term for the higher-order terms.
  EXPECT_LT(max_err_moving, 1.1 * bound_moving);
  // Settled: O(n^-4) per move (< 1e-10 rad for n >= 100) plus rounding.
  EXPECT_LT(max_err_settled, 1e-9);
  EXPECT_EQ(seen.size(), plan.poses.size());
  EXPECT_GT(moving, 0);
  EXPECT_EQ(spinning_settled, 12 * std::llround(o.fixture.hold_s * o.rate_hz));
}

// ------------------------------------------------------------------ log rows
// Per-pose sample means agree with the paper's model evaluated at each
// sample's true temperature (the exact noise-free mean), within the noise.
TEST(Simulator, PoseMeansMatchThePaperModel) {
  const SimulateOptions o;  // the default sweep: 6 plateaus at 100 Hz
  struct Run {
    int plateau = -1, pose = -1;
    long long n = 0;
    std::array<Eigen::Vector3d, 2> sum_out{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
    std::array<Eigen::Vector3d, 2> sum_model{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
    double temp_sum = 0;
  };
  std::vector<Run> runs;
  TruthArtifact truth = UnitTruth(o);
  int prev_pose = -1;
  const SimulateSummary summary = SimulateRows(o, &truth, [&](const SimRow& r) {
    if (r.pose < 0) {
      prev_pose = -1;
      return;
    }
    if (r.pose != prev_pose) runs.push_back(Run{r.plateau, r.pose});
    prev_pose = r.pose;
    Run& run = runs.back();
    ++run.n;
    run.temp_sum += r.sensor_c;
    for (Sensor s : kSensors) {
      const int i = static_cast<int>(s);
      run.sum_out[i] += r.out[i];
      run.sum_model[i] += truth.Evaluate(s, r.sensor_c).Predict(r.s_true[i]);
    }
  });
  ASSERT_EQ(summary.plateaus.size(), 6u);
  ASSERT_EQ(runs.size(), 6u * 27u);
  ASSERT_EQ(truth.plateaus.size(), 6u);
  double chi2 = 0;
  int dof = 0;
  std::vector<double> plateau_temp_sum(6, 0);
  std::vector<long long> plateau_n(6, 0);
  for (const Run& run : runs) {
    plateau_temp_sum[run.plateau] += run.temp_sum;
    plateau_n[run.plateau] += run.n;
    for (Sensor s : kSensors) {
      const int i = static_cast<int>(s);
      const Eigen::Vector3d sigma = NoiseSigmaPerSample(truth, s, o.rate_hz);
      const Eigen::Vector3d diff = (run.sum_out[i] - run.sum_model[i]) / run.n;
      for (int a = 0; a < 3; ++a) {
        // Standard error of a mean of n samples of (noise + rounding error);
        // the rounding bias is < 1e-5 counts (see OutputVariance).
        const double se = std::sqrt(OutputVariance(sigma[a], true) / run.n);
        EXPECT_LT(std::abs(diff[a]), 5 * se)
            << SensorName(s) << " axis " << a << " pose " << run.pose << " plateau " << run.plateau;
        chi2 += diff[a] * diff[a] / (se * se);
        ++dof;
      }
    }
  }
  // The normalised squares add up to chi-square(dof): mean dof, sd sqrt(2 dof).
  EXPECT_NEAR(chi2, dof, 5 * std::sqrt(2.0 * dof));
  // Plateau truths: mean true temperature over the settled poses, and the
  // parameters there.
  for (int p = 0; p < 6; ++p) {
    EXPECT_NEAR(truth.plateaus[p].temp_c, plateau_temp_sum[p] / plateau_n[p], 1e-9);
    EXPECT_EQ(truth.plateaus[p].setpoint_c, o.chamber.setpoints_c[p]);
    // Settled at setpoint + self-heating, up to what the exponentials still
    // have to go when the sensor moves at settle_c_per_min: at most
    // rate * max(time constant) = 0.05 / 60 °C/s * 180 s = 0.15 °C.
    const double residual = o.chamber.settle_c_per_min / 60 *
                            std::max(o.chamber.sensor_lag_s, o.chamber.self_heating_tau_s);
    EXPECT_NEAR(truth.plateaus[p].temp_c, o.chamber.setpoints_c[p] + o.chamber.self_heating_c,
                residual);
    for (Sensor s : kSensors) {
      const ParamVector want = truth.Evaluate(s, truth.plateaus[p].temp_c).ToVector();
      EXPECT_EQ(truth.plateaus[p].params[static_cast<int>(s)], want);
    }
  }
  EXPECT_EQ(summary.saturated_samples[0] + summary.saturated_samples[1], 0);
  EXPECT_TRUE(summary.warnings.empty());
}

// The static noise interval of each plateau has the documented white noise:
// per-sample std = density * sqrt(rate), plus rounding.
TEST(Simulator, NoiseIntervalStdMatchesDensity) {
  SimulateOptions o = SmallOptions();
  o.noise_interval_s = 200;  // 10000 samples per plateau at 50 Hz
  TruthArtifact truth = UnitTruth(o);
  std::array<Eigen::Vector3d, 2> sum_sq{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  long long n = 0;
  std::vector<SimulatedPlateau> plateaus;
  const SimulateSummary summary = SimulateRows(o, &truth, [&](const SimRow&) {});
  SimulateRows(o, &truth, [&](const SimRow& r) {
    for (const SimulatedPlateau& p : summary.plateaus) {
      if (r.t_s >= p.t_noise_start_s && r.t_s < p.t_tumble_start_s) {
        ASSERT_EQ(r.pose, -1);
        ASSERT_EQ(r.s_true[1].norm(), 0.0);
        ++n;
        for (Sensor s : kSensors) {
          const int i = static_cast<int>(s);
          const Eigen::Vector3d d = r.out[i] - truth.Evaluate(s, r.sensor_c).Predict(r.s_true[i]);
          sum_sq[i] += d.cwiseProduct(d);
        }
      }
    }
  });
  ASSERT_EQ(n, 2 * 10000);
  for (Sensor s : kSensors) {
    const int i = static_cast<int>(s);
    const Eigen::Vector3d sigma = NoiseSigmaPerSample(truth, s, o.rate_hz);
    for (int a = 0; a < 3; ++a) {
      const double want = OutputVariance(sigma[a], true);
      // Mean square of n residuals: relative sd sqrt(2/n).
      EXPECT_NEAR(sum_sq[i][a] / n / want, 1.0, 5 * std::sqrt(2.0 / n)) << SensorName(s) << a;
    }
  }
}

// ------------------------------------------------------------------ fast path
TEST(SimulatePoseStats, MeansAndCovariancesFollowTheModel) {
  const ChipModel chip = Adxl345Itg3200();
  const PosePlan plan = DefaultPosePlan(100);
  const int n = 4000;
  for (bool si : {false, true}) {
    const TruthArtifact truth = DrawTruth(chip, 11, si, 9.80665, 100);
    const std::vector<PoseStats> stats = SimulatePoseStats(truth, plan, 60.0, n, 99);
    ASSERT_EQ(stats.size(), plan.poses.size());
    double chi2 = 0;
    int dof = 0;
    for (size_t j = 0; j < stats.size(); ++j) {
      const Pose& pose = plan.poses[j];
      EXPECT_EQ(stats[j].pose, pose.id);
      EXPECT_EQ(stats[j].n_samples, n);
      EXPECT_EQ(stats[j].temp_c, 60.0);
      const std::array<Eigen::Vector3d, 2> s_true = {truth.gravity_mps2 * pose.up,
                                                     pose.rate_dps * kDeg};
      for (Sensor s : kSensors) {
        const int i = static_cast<int>(s);
        const Eigen::Vector3d sigma = NoiseSigmaPerSample(truth, s, 100);
        const Eigen::Vector3d want = truth.Evaluate(s, 60.0).Predict(s_true[i]);
        for (int a = 0; a < 3; ++a) {
          const double var = OutputVariance(sigma[a], !si);
          const double se = std::sqrt(var / n);
          EXPECT_LT(std::abs(stats[j].mean[i][a] - want[a]), 5 * se);
          chi2 += std::pow((stats[j].mean[i][a] - want[a]) / se, 2);
          ++dof;
          // Sample variance: relative sd sqrt(2/(n-1)).
          EXPECT_NEAR(stats[j].cov[i](a, a) / var, 1.0, 5 * std::sqrt(2.0 / (n - 1)));
          // Independent axes: correlation sd 1/sqrt(n).
          const int b = (a + 1) % 3;
          const double corr =
              stats[j].cov[i](a, b) / std::sqrt(stats[j].cov[i](a, a) * stats[j].cov[i](b, b));
          EXPECT_LT(std::abs(corr), 5 / std::sqrt(n));
        }
      }
    }
    EXPECT_NEAR(chi2, dof, 5 * std::sqrt(2.0 * dof));
    if (!si) {
      // Counts are integers, so their means are multiples of 1/n.
      EXPECT_EQ(stats[0].mean[0][2] * n, std::round(stats[0].mean[0][2] * n));
    }
  }
  // Deterministic for a seed.
  const TruthArtifact truth = DrawTruth(chip, 11, false, 9.80665, 100);
  const auto a = SimulatePoseStats(truth, plan, 0.0, 10, 5);
  const auto b = SimulatePoseStats(truth, plan, 0.0, 10, 5);
  const auto c = SimulatePoseStats(truth, plan, 0.0, 10, 6);
  EXPECT_EQ(a[3].mean[1], b[3].mean[1]);
  EXPECT_NE(a[3].mean[1], c[3].mean[1]);
}

TEST(SimulatePlateaus, BuildsAPlateausArtifactWithTruth) {
  TruthArtifact truth = DrawTruth(Adxl345Itg3200(), 2, false, 9.80665, 100);
  const PosePlan plan = DefaultPosePlan(100);
  const PlateausArtifact a = SimulatePlateaus(&truth, plan, {-20, 25, 70, 30}, 200, 1, "u1");
  ASSERT_EQ(a.plateaus.size(), 4u);
  ASSERT_EQ(truth.plateaus.size(), 4u);
  EXPECT_EQ(a.plateaus[0].direction, PlateauDirection::kFirst);
  EXPECT_EQ(a.plateaus[2].direction, PlateauDirection::kHeating);
  EXPECT_EQ(a.plateaus[3].direction, PlateauDirection::kCooling);
  for (const Plateau& p : a.plateaus) EXPECT_EQ(p.poses.size(), plan.poses.size());
  EXPECT_LT(a.plateaus[0].t_end_s, a.plateaus[1].t_start_s);
  EXPECT_NE(a.plateaus[1].poses[0].mean[0], a.plateaus[3].poses[0].mean[0]);
  EXPECT_EQ(truth.plateaus[2].temp_c, 70);
  // Round-trips through the artifact writer (finite, well-formed).
  const PlateausArtifact back = ParsePlateaus(FormatPlateaus(a), "mem");
  EXPECT_EQ(back.plateaus.size(), 4u);
}

// ------------------------------------------------------------------ saturation
TEST(Simulator, OutputsSaturateAtTheRegisterRange) {
  const ChipModel chip = Adxl345Itg3200();
  // 200 m/s^2 is 20 g (> 16 g) and 3000 °/s is beyond the gyro's 2279 °/s
  // register limit.
  const TruthArtifact truth = DrawTruth(chip, 1, false, 200.0, 100);
  PosePlan plan;
  Pose p;
  p.id = 0;
  p.up = Eigen::Vector3d::UnitZ();
  p.rate_dps = Eigen::Vector3d(0, 0, 3000);
  plan.poses.push_back(p);
  p.id = 1;
  p.up = -Eigen::Vector3d::UnitZ();
  p.rate_dps = Eigen::Vector3d(0, 0, 3000);  // -3000 °/s about up
  plan.poses.push_back(p);
  const auto stats = SimulatePoseStats(truth, plan, 25.0, 100, 1);
  EXPECT_EQ(stats[0].mean[0][2], 4095);
  EXPECT_EQ(stats[1].mean[0][2], -4096);
  EXPECT_EQ(stats[0].mean[1][2], 32767);
  EXPECT_EQ(stats[1].mean[1][2], 32767);  // -z face turning -3000 °/s about its up (-z)
  EXPECT_EQ(stats[0].cov[0](2, 2), 0.0);
  EXPECT_EQ(stats[0].cov[1](2, 2), 0.0);
  // In SI mode the limits are the register's, divided by nominal K.
  const TruthArtifact si = DrawTruth(chip, 1, true, 200.0, 100);
  const auto si_stats = SimulatePoseStats(si, plan, 25.0, 100, 1);
  EXPECT_DOUBLE_EQ(si_stats[0].mean[0][2], 4095 / chip.sensor[0].nominal_counts_per_si);

  // The full log clamps too and counts what it clamped.
  SimulateOptions o = SmallOptions();
  o.chamber.setpoints_c = {25};
  o.gravity_mps2 = 200;
  long long out_of_range = 0;
  const SimulateSummary s = SimulateRows(o, nullptr, [&](const SimRow& r) {
    for (int a = 0; a < 3; ++a) {
      out_of_range += r.out[0][a] < -4096 || r.out[0][a] > 4095;
      EXPECT_EQ(r.out[0][a], std::round(r.out[0][a]));
    }
  });
  EXPECT_EQ(out_of_range, 0);
  EXPECT_GT(s.saturated_samples[0], 0);
  EXPECT_EQ(s.saturated_samples[1], 0);
}

// ------------------------------------------------------------------ effects
// Rows of a one-plateau SI sweep (no rounding, so that two runs with the
// same seed draw the same noise and differ by exactly the effect's term).
std::vector<SimRow> EffectRows(const SimulateOptions& o) {
  std::vector<SimRow> rows;
  SimulateRows(o, nullptr, [&](const SimRow& r) { rows.push_back(r); });
  return rows;
}

SimulateOptions EffectOptions() {
  SimulateOptions o = SmallOptions();
  o.chamber.setpoints_c = {25};
  o.si_units = true;
  return o;
}

// The lever arm adds omega x (omega x r) to the specific force of spinning
// poses and nothing at rest; the output moves by K inv(T) of it. Both are
// identities of the same noise draws, exact to rounding (1e-9 of g).
TEST(SimulatorEffects, LeverArmAddsTheCentripetalAcceleration) {
  SimulateOptions o = EffectOptions();
  const std::vector<SimRow> plain = EffectRows(o);
  o.lever_arm_m = Eigen::Vector3d(0.03, 0.02, 0.01);
  const std::vector<SimRow> arm = EffectRows(o);
  const TruthArtifact truth = UnitTruth(o);
  ASSERT_EQ(plain.size(), arm.size());
  int spinning = 0;
  for (size_t i = 0; i < arm.size(); ++i) {
    const Eigen::Vector3d w = plain[i].s_true[1];
    const Eigen::Vector3d c = w.cross(w.cross(o.lever_arm_m));
    EXPECT_LT((arm[i].s_true[0] - plain[i].s_true[0] - c).norm(), 1e-12);
    if (arm[i].pose >= 0 && w.norm() > 1) {
      ++spinning;
      // The mean of a pose is g up + c: c is -|w|^2 r_perp, here non-zero.
      EXPECT_GT(c.norm(), 0.5 * w.squaredNorm() * 0.01);
      const Eigen::Matrix3d m = truth.Evaluate(Sensor::kAccel, arm[i].sensor_c).M();
      EXPECT_LT((arm[i].out[0] - plain[i].out[0] - m * c).norm(), 1e-9);
    }
    EXPECT_EQ(arm[i].out[1], plain[i].out[1]);
  }
  EXPECT_GT(spinning, 0);
}

// K_g f enters the gyroscope's input: at rest the output moves by
// K inv(T) K_g g up.
TEST(SimulatorEffects, GSensitivityAddsKgTimesSpecificForce) {
  SimulateOptions o = EffectOptions();
  const std::vector<SimRow> plain = EffectRows(o);
  o.g_sensitivity = Eigen::Matrix3d::Identity() * (0.1 * kDeg / kStandardGravity);
  const std::vector<SimRow> kg = EffectRows(o);
  const TruthArtifact truth = UnitTruth(o);
  for (size_t i = 0; i < kg.size(); ++i) {
    const Eigen::Vector3d f = plain[i].s_true[0];
    const Eigen::Matrix3d m = truth.Evaluate(Sensor::kGyro, kg[i].sensor_c).M();
    EXPECT_LT((kg[i].out[1] - plain[i].out[1] - m * o.g_sensitivity * f).norm(), 1e-12);
    EXPECT_EQ(kg[i].out[0], plain[i].out[0]);
  }
}

// The quadratic term is q u^2 / FS: at full-scale input (u = FS) it is q FS.
TEST(SimulatorEffects, QuadraticScaleIsAFractionOfFullScale) {
  SimulateOptions o = EffectOptions();
  const std::vector<SimRow> plain = EffectRows(o);
  o.quadratic_scale[0] = Eigen::Vector3d(0.01, -0.02, 0.005);
  const std::vector<SimRow> quad = EffectRows(o);
  const TruthArtifact truth = UnitTruth(o);
  const double fs = MakeOutputStage(o.chip, true).max_output[0];
  for (size_t i = 0; i < quad.size(); i += 97) {
    const Eigen::Vector3d u =
        truth.Evaluate(Sensor::kAccel, quad[i].sensor_c).M() * plain[i].s_true[0];
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(quad[i].out[0][a] - plain[i].out[0][a],
                  o.quadratic_scale[0][a] * u[a] * u[a] / fs, 1e-12);
    }
  }
}

// Clipping saturates the output at +-N counts and counts what it clipped;
// everything inside the level is unchanged. At 2100 deg/s the ITG-3200's
// spin axis reads >= 0.98 x 14.375 x 2100 - 72 > 29500 counts unclipped.
TEST(SimulatorEffects, ClippingSaturatesAtTheLevel) {
  SimulateOptions o = SmallOptions();
  o.chamber.setpoints_c = {25};
  o.rate_table_dps = 2100;
  const std::vector<SimRow> plain = EffectRows(o);
  o.gyro_clip_counts = 28750;
  std::vector<SimRow> clipped;
  const SimulateSummary s =
      SimulateRows(o, nullptr, [&](const SimRow& r) { clipped.push_back(r); });
  long long expected = 0;
  for (size_t i = 0; i < clipped.size(); ++i) {
    for (int a = 0; a < 3; ++a) {
      const double v = plain[i].out[1][a];
      const double want = std::clamp(v, -28750.0, 28750.0);
      EXPECT_EQ(clipped[i].out[1][a], want);
      expected += v != want;
    }
    EXPECT_EQ(clipped[i].out[0], plain[i].out[0]);
  }
  EXPECT_GT(expected, 0);
  EXPECT_EQ(s.saturated_samples[1], expected);
}

// The mislabelled hold carries the other label in that plateau only; the
// data are those of the true pose.
TEST(SimulatorEffects, MislabelRelabelsOneHold) {
  SimulateOptions o = SmallOptions();
  const std::vector<SimRow> plain = EffectRows(o);
  o.mislabel = {1, 5, 8};
  const std::vector<SimRow> ml = EffectRows(o);
  int relabelled = 0;
  for (size_t i = 0; i < ml.size(); ++i) {
    EXPECT_EQ(ml[i].out[0], plain[i].out[0]);
    const bool hit = plain[i].plateau == 1 && plain[i].pose == 5;
    EXPECT_EQ(ml[i].pose, hit ? 8 : plain[i].pose);
    relabelled += hit;
  }
  EXPECT_EQ(relabelled, std::llround(o.fixture.hold_s * o.rate_hz));
}

// ------------------------------------------------------------------ files
TEST(Simulate, SameSeedSameBytesAndGzipHoldsTheSameText) {
  TempDir tmp;
  SimulateOptions o = SmallOptions();
  const SimulateSummary s1 = Simulate(o, tmp.File("a"));
  Simulate(o, tmp.File("b"));
  for (const char* f : {"log.csv", "plan.csv", "truth.json"}) {
    EXPECT_EQ(ReadFile(tmp.File("a/") + f), ReadFile(tmp.File("b/") + f)) << f;
  }
  EXPECT_EQ(s1.log_text_bytes, static_cast<long long>(ReadFile(tmp.File("a/log.csv")).size()));
  o.gzip = true;
  const SimulateSummary gz = Simulate(o, tmp.File("c"));
  Simulate(o, tmp.File("d"));
  const std::string gz_bytes = ReadFile(tmp.File("c/log.csv.gz"));
  EXPECT_EQ(gz_bytes, ReadFile(tmp.File("d/log.csv.gz")));
  EXPECT_EQ(gz.log_file_bytes, static_cast<long long>(gz_bytes.size()));
  EXPECT_LT(gz.log_file_bytes, gz.log_text_bytes);
  EXPECT_EQ(Gunzip(gz_bytes), ReadFile(tmp.File("a/log.csv")));
  EXPECT_EQ(ReadFile(tmp.File("c/truth.json")), ReadFile(tmp.File("a/truth.json")));
  // Writing the plain log into the gzip folder replaces the stale .gz.
  o.gzip = false;
  Simulate(o, tmp.File("c"));
  EXPECT_FALSE(std::filesystem::exists(tmp.File("c/log.csv.gz")));
  // Another seed, another sweep; no temporary files left behind.
  o.seed = 8;
  Simulate(o, tmp.File("e"));
  EXPECT_NE(ReadFile(tmp.File("e/log.csv")), ReadFile(tmp.File("a/log.csv")));
  for (const auto& entry : std::filesystem::directory_iterator(tmp.File("e"))) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp"), std::string::npos);
  }
}

TEST(Simulate, LogFollowsTheV1FormatAndThePlan) {
  TempDir tmp;
  const SimulateOptions o = SmallOptions();
  const SimulateSummary summary = Simulate(o, tmp.File("out"));
  const std::string text = ReadFile(tmp.File("out/log.csv"));
  EXPECT_EQ(ReadFile(tmp.File("out/plan.csv")), FormatPosePlan(DefaultPosePlan(o.rate_table_dps)));
  const PosePlan plan = ReadPosePlan(tmp.File("out/plan.csv"));
  const TruthArtifact truth = ReadTruth(tmp.File("out/truth.json"));
  ASSERT_EQ(truth.plateaus.size(), 2u);
  EXPECT_EQ(truth.rate_hz, 50);

  std::map<std::string, std::string> meta;
  std::vector<std::string_view> lines;
  size_t pos = 0;
  while (pos < text.size()) {
    const size_t eol = text.find('\n', pos);
    ASSERT_NE(eol, std::string::npos) << "last line not terminated";
    lines.push_back(std::string_view(text).substr(pos, eol - pos));
    pos = eol + 1;
  }
  size_t i = 0;
  for (; i < lines.size() && !lines[i].empty() && lines[i][0] == '#'; ++i) {
    const size_t colon = lines[i].find(':');
    ASSERT_NE(colon, std::string::npos);
    meta[std::string(Trim(lines[i].substr(1, colon - 1)))] =
        std::string(Trim(lines[i].substr(colon + 1)));
  }
  EXPECT_EQ(meta["format"], "chambercal-log/1");
  EXPECT_EQ(meta["unit"], "sim-7");
  EXPECT_EQ(meta["sensor"], "adxl345_itg3200");
  EXPECT_EQ(meta["rate_hz"], "50");
  EXPECT_EQ(meta["accel_unit"], "counts");
  EXPECT_EQ(meta["gyro_unit"], "counts");
  EXPECT_EQ(meta["gravity_mps2"], "9.80665");
  EXPECT_EQ(meta["seed"], "7");
  ASSERT_LT(i, lines.size());
  EXPECT_EQ(lines[i], "t,temp_c,ax,ay,az,gx,gy,gz,pose,chamber_c");
  ++i;

  // Data rows: t = k / rate exactly, integer counts, pose ids from the plan,
  // each plateau running the plan's poses in order with hold_s * rate samples.
  const long long hold = std::llround(o.fixture.hold_s * o.rate_hz);
  std::vector<std::pair<int, long long>> runs;  // (pose, samples)
  long long k = 0;
  long long prev_pose = -1;
  for (; i < lines.size(); ++i, ++k) {
    const auto f = SplitFields(lines[i], ',');
    ASSERT_EQ(f.size(), 10u) << lines[i];
    double t, temp, chamber;
    ASSERT_TRUE(ParseDouble(f[0], &t));
    EXPECT_EQ(t, static_cast<double>(k) / o.rate_hz);
    ASSERT_TRUE(ParseDouble(f[1], &temp));
    const size_t dot = f[1].find('.');
    ASSERT_NE(dot, std::string_view::npos);
    EXPECT_EQ(f[1].size() - dot - 1, 2u) << f[1];  // 0.01 °C resolution
    for (int c = 2; c < 8; ++c) {
      long long v;
      ASSERT_TRUE(ParseInt(f[c], &v)) << f[c];
    }
    long long pose;
    ASSERT_TRUE(ParseInt(f[8], &pose));
    ASSERT_TRUE(pose == -1 || plan.Find(static_cast<int>(pose)) >= 0) << pose;
    ASSERT_TRUE(ParseDouble(f[9], &chamber));
    EXPECT_GE(chamber, 10 - 1e-9);
    EXPECT_LE(chamber, 40 + 1e-9);
    if (pose >= 0) {
      if (pose != prev_pose) runs.push_back({static_cast<int>(pose), 0});
      ++runs.back().second;
    }
    prev_pose = pose;
  }
  EXPECT_EQ(k, summary.rows);
  ASSERT_EQ(runs.size(), 2 * plan.poses.size());
  for (size_t r = 0; r < runs.size(); ++r) {
    EXPECT_EQ(runs[r].first, plan.poses[r % plan.poses.size()].id);
    EXPECT_EQ(runs[r].second, hold);
  }
}

TEST(Simulate, ChamberRampsLagsAndSettles) {
  SimulateOptions o = SmallOptions();
  o.chamber.self_heating_c = 0;  // lag alone, to check it against theory
  std::vector<double> t, chamber, sensor;
  const SimulateSummary s = SimulateRows(o, nullptr, [&](const SimRow& r) {
    t.push_back(r.t_s);
    chamber.push_back(r.chamber_c);
    sensor.push_back(r.sensor_c);
  });
  ASSERT_EQ(s.plateaus.size(), 2u);
  const SimulatedPlateau& p = s.plateaus[1];
  // The ramp takes 30 °C / 15 °C/min = 120 s.
  EXPECT_NEAR(p.t_soak_start_s - p.t_ramp_start_s, 120.0, 1.0 / o.rate_hz + 1e-9);
  const long long end_of_ramp = std::llround(p.t_soak_start_s * o.rate_hz) - 1;
  // A first-order lag (tau 20 s) behind a ramp of slope r = 0.25 °C/s trails by
  // r tau (1 - exp(-T / tau)) after T = 120 s. Tolerance: the offset left from
  // the previous soak (settle rate * tau = 0.017 °C, decayed by exp(-6)) and
  // one sample of ramp (0.005 °C).
  const double r = 15.0 / 60, tau = 20;
  EXPECT_NEAR(chamber[end_of_ramp] - sensor[end_of_ramp], r * tau * (1 - std::exp(-120 / tau)),
              0.01);
  // The noise interval starts once the sensor moves slower than 0.05 °C/min.
  const long long settled = std::llround(p.t_noise_start_s * o.rate_hz);
  const double rate_c_per_min = (sensor[settled + 1] - sensor[settled - 1]) * o.rate_hz / 2 * 60;
  EXPECT_LT(std::abs(rate_c_per_min), o.chamber.settle_c_per_min);
  const double before = (sensor[settled - 1] - sensor[settled - 3]) * o.rate_hz / 2 * 60;
  EXPECT_GT(std::abs(before), o.chamber.settle_c_per_min * 0.99);
  EXPECT_GE(p.t_noise_start_s - p.t_soak_start_s, o.chamber.min_soak_s);
  EXPECT_NEAR(p.t_tumble_start_s - p.t_noise_start_s, o.noise_interval_s, 1e-9);
  EXPECT_TRUE(p.settled);
  EXPECT_LT(p.temp_max_c - p.temp_min_c, 0.3);
}

// Leaving out the optional columns removes them and changes nothing else.
TEST(Simulate, OptionalColumnsCanBeLeftOut) {
  TempDir tmp;
  SimulateOptions o = SmallOptions();
  o.chamber.setpoints_c = {25};
  Simulate(o, tmp.File("full"));
  o.pose_column = false;
  Simulate(o, tmp.File("no_pose"));
  o.chamber_column = false;
  Simulate(o, tmp.File("bare"));
  const auto lines = [](const std::string& text) {
    std::vector<std::string> out;
    for (std::string_view l : SplitFields(text, '\n')) {
      if (!l.empty() && l[0] != '#') out.emplace_back(l);
    }
    return out;
  };
  const auto full = lines(ReadFile(tmp.File("full/log.csv")));
  const auto no_pose = lines(ReadFile(tmp.File("no_pose/log.csv")));
  const auto bare = lines(ReadFile(tmp.File("bare/log.csv")));
  ASSERT_EQ(full.size(), no_pose.size());
  ASSERT_EQ(full.size(), bare.size());
  EXPECT_EQ(no_pose[0], "t,temp_c,ax,ay,az,gx,gy,gz,chamber_c");
  EXPECT_EQ(bare[0], "t,temp_c,ax,ay,az,gx,gy,gz");
  for (size_t i = 0; i < full.size(); ++i) {
    const auto f = SplitFields(full[i], ',');
    ASSERT_EQ(f.size(), 10u);
    std::string want_bare(f[0]);
    for (int c = 1; c < 8; ++c) want_bare += "," + std::string(f[c]);
    ASSERT_EQ(bare[i], want_bare);
    ASSERT_EQ(no_pose[i], want_bare + "," + std::string(f[9]));
  }
}

// datasets/sample/ is exactly what the command in datasets/README.md writes
// (these options); a change to the generator that alters it must regenerate
// the sample deliberately.
TEST(Simulate, RegeneratesTheBundledSample) {
  const std::string sample = std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/sample";
  TempDir tmp;
  SimulateOptions o;
  o.seed = 20240601;
  o.unit_id = "sample-01";
  o.rate_hz = 50;
  o.chamber.setpoints_c = {-40, -10, 20, 50, 80};
  o.chamber.ramp_c_per_min = 10;
  o.fixture.hold_s = 4;
  o.noise_interval_s = 40;
  o.gzip = true;
  o.gzip_level = 9;
  const SimulateSummary s = Simulate(o, tmp.File("sample"));
  for (const char* f : {"log.csv.gz", "plan.csv", "truth.json"}) {
    EXPECT_TRUE(ReadFile(tmp.File("sample/") + f) == ReadFile(sample + "/" + f))
        << f << " differs from " << sample << "; regenerate it with the README command";
  }
  // Small enough to ship, large enough to fit: 200 samples per pose.
  EXPECT_LT(s.log_file_bytes, 3000000);
  EXPECT_EQ(std::llround(o.fixture.hold_s * o.rate_hz), 200);
}

// ------------------------------------------------------------------ checks
TEST(Simulate, RejectsBadOptionsAndPlans) {
  SimulateOptions o = SmallOptions();
  o.rate_hz = 0;
  try {
    SimulateRows(o, nullptr, [](const SimRow&) {});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kUsage);
    EXPECT_NE(e.message().find("rate_hz"), std::string::npos);
  }
  o = SmallOptions();
  o.chamber.ramp_c_per_min = -1;
  EXPECT_THROW(SimulateRows(o, nullptr, [](const SimRow&) {}), Error);
  o = SmallOptions();
  PosePlan plan = DefaultPosePlan(100);
  plan.poses[6].rate_dps = Eigen::Vector3d(0, 100, 0);  // pose 6 is up +x
  o.plan = plan;
  try {
    SimulateRows(o, nullptr, [](const SimRow&) {});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
  }
}

TEST(LogWriter, FixedDecimalsRoundHalfAwayFromZero) {
  auto fixed = [](double v, int d) {
    char buf[64];
    return std::string(buf, AppendFixed(buf, v, d));
  };
  EXPECT_EQ(fixed(-40, 2), "-40.00");
  EXPECT_EQ(fixed(0, 2), "0.00");
  EXPECT_EQ(fixed(-0.004, 2), "0.00");
  EXPECT_EQ(fixed(-0.006, 2), "-0.01");
  EXPECT_EQ(fixed(12.3456, 2), "12.35");
  EXPECT_EQ(fixed(85.07, 1), "85.1");
  EXPECT_EQ(fixed(3.5, 0), "4");
  EXPECT_EQ(fixed(0.1, -1), "0.1");
  char buf[64];
  EXPECT_EQ(std::string(buf, AppendInt(buf, -4096)), "-4096");
  EXPECT_EQ(std::string(buf, AppendShortest(buf, 0.07)), "0.07");
}

}  // namespace
}  // namespace chambercal
