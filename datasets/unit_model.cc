#include "datasets/unit_model.h"

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "datasets/random.h"

namespace chambercal {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
// "g" of the datasheets' LSB/g and mg figures.
constexpr double kDatasheetG = 9.80665;
constexpr double kMilliG = 1e-3 * kDatasheetG;  // m/s^2

// Random-stream ids (see SimMixSeed) so that truth and noise never share draws.
constexpr uint64_t kTruthStream = 1;

CoeffRange Range(double center, double min_abs, double max_abs) {
  return CoeffRange{center, min_abs, max_abs};
}

void SetMisalignment(ChipSensorModel* s, double c0_max_rad, double c1_max_rad_per_c) {
  for (int j = kAlphaXY; j <= kAlphaZY; ++j) {
    s->coeffs[j] = {Range(0, 0, c0_max_rad), Range(0, 0, c1_max_rad_per_c), Range(0, 0, 0),
                    Range(0, 0, 0)};
  }
}

}  // namespace

ChipModel Adxl345Itg3200() {
  ChipModel chip;
  chip.name = "adxl345_itg3200";

  ChipSensorModel& a = chip.sensor[static_cast<int>(Sensor::kAccel)];
  a.nominal_counts_per_si = 256.0 / kDatasheetG;  // 256 LSB/g, full resolution
  for (int i = kKx; i <= kKz; ++i) {
    a.coeffs[i] = {Range(1, 0, 0.01), Range(0, 0, 1e-4), Range(0, 0, 3e-7), Range(0, 0, 3e-9)};
  }
  for (int i = kBx; i <= kBy; ++i) {
    a.coeffs[i] = {Range(0, 0, 35 * kMilliG), Range(0, 0, 0.4 * kMilliG),
                   Range(0, 0, 0.004 * kMilliG), Range(0, 0, 2e-5 * kMilliG)};
  }
  a.coeffs[kBz] = {Range(0, 0, 40 * kMilliG), Range(0, 0, 1.2 * kMilliG),
                   Range(0, 0, 0.01 * kMilliG), Range(0, 0, 5e-5 * kMilliG)};
  SetMisalignment(&a, 0.5 * kDeg, 1e-5);
  a.noise_density_si = Eigen::Vector3d(290e-6, 290e-6, 430e-6) * kDatasheetG;
  a.min_counts = -4096;  // ±16 g at 256 LSB/g, 13-bit two's complement
  a.max_counts = 4095;

  ChipSensorModel& g = chip.sensor[static_cast<int>(Sensor::kGyro)];
  g.nominal_counts_per_si = 14.375 / kDeg;  // 14.375 LSB/(°/s)
  for (int i = kKx; i <= kKz; ++i) {
    g.coeffs[i] = {Range(1, 0, 0.02), Range(0, 0, 3e-4), Range(0, 0, 2e-6), Range(0, 0, 1e-8)};
  }
  for (int i = kBx; i <= kBz; ++i) {
    g.coeffs[i] = {Range(0, 0, 5 * kDeg), Range(0, 0.03 * kDeg, 0.07 * kDeg),
                   Range(0, 1e-4 * kDeg, 3e-4 * kDeg), Range(0, 1e-6 * kDeg, 3e-6 * kDeg)};
  }
  SetMisalignment(&g, 0.5 * kDeg, 1e-5);
  g.noise_density_si = Eigen::Vector3d::Constant(0.03 * kDeg);
  g.min_counts = -32768;  // 16-bit register; ±2000 °/s is 28750 counts
  g.max_counts = 32767;
  return chip;
}

double CoeffScale(const ChipSensorModel& sensor, int param, bool si_units) {
  if (param >= kAlphaXY) return 1.0;  // radians either way
  return si_units ? 1.0 : sensor.nominal_counts_per_si;
}

const char* OutputUnitName(Sensor sensor, bool si_units) {
  if (!si_units) return "counts";
  return sensor == Sensor::kAccel ? "m/s^2" : "rad/s";
}

TruthArtifact DrawTruth(const ChipModel& chip, uint64_t seed, bool si_units, double gravity_mps2,
                        double rate_hz) {
  if (!(gravity_mps2 > 0) || !std::isfinite(gravity_mps2)) {
    throw Error(ErrorKind::kUsage, "gravity must be a positive number of m/s^2",
                "pass --gravity (e.g. 9.80665)");
  }
  if (!(rate_hz > 0) || !std::isfinite(rate_hz)) {
    throw Error(ErrorKind::kUsage, "sample rate must be positive", "pass --rate-hz (e.g. 100)");
  }
  TruthArtifact truth;
  truth.t_ref_c = 25;
  truth.gravity_mps2 = gravity_mps2;
  truth.rate_hz = rate_hz;
  SimRng rng(seed, kTruthStream);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const ChipSensorModel& model = chip.sensor[si];
    truth.units[si] = OutputUnitName(s, si_units);
    for (int p = 0; p < kNumParams; ++p) {
      const double scale = CoeffScale(model, p, si_units);
      for (int c = 0; c < 4; ++c) {
        const CoeffRange& r = model.coeffs[p][c];
        // Always two draws per coefficient, so that changing one range leaves
        // every other coefficient of the unit unchanged.
        const double sign = rng.Sign();
        const double mag = rng.Uniform(r.min_abs, r.max_abs);
        truth.coeffs[si][p][c] = scale * (r.center + sign * mag);
      }
    }
    const double out_scale = si_units ? 1.0 : model.nominal_counts_per_si;
    truth.noise_density[si] = model.noise_density_si * out_scale;
  }
  return truth;
}

OutputStage MakeOutputStage(const ChipModel& chip, bool si_units) {
  OutputStage stage;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const ChipSensorModel& m = chip.sensor[si];
    const double scale = si_units ? 1.0 / m.nominal_counts_per_si : 1.0;
    stage.round_to_integer[si] = !si_units;
    stage.min_output[si] = m.min_counts * scale;
    stage.max_output[si] = m.max_counts * scale;
  }
  return stage;
}

bool TruthIsSi(const TruthArtifact& truth) { return truth.units[0] != "counts"; }

Eigen::Vector3d NoiseSigmaPerSample(const TruthArtifact& truth, Sensor sensor, double rate_hz) {
  return truth.noise_density[static_cast<int>(sensor)] * std::sqrt(rate_hz);
}

}  // namespace chambercal
