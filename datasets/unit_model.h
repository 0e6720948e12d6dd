// Simulated IMU units: how the 24 parameters of the paper's model (eq. 3-5)
// vary from unit to unit and with temperature, and what the output stage of
// the chip does with the analog value (white noise, rounding, saturation).
//
// Each parameter p of each sensor is a cubic in dT = temp_c - 25 °C:
//
//   p(dT) = c0 + c1 dT + c2 dT^2 + c3 dT^3
//
// and a unit is one draw of the 2 x 12 x 4 coefficients from a ChipModel.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>

#include "core/artifacts.h"
#include "core/sensor_model.h"

namespace chambercal {

// Unit-to-unit spread of one polynomial coefficient: a unit's value is
//   center + sign * U(min_abs, max_abs),   sign = +-1 with probability 1/2.
// min_abs > 0 forces an effect to be present (e.g. visible curvature).
struct CoeffRange {
  double center = 0;
  double min_abs = 0;
  double max_abs = 0;
};

// One sensor (accelerometer or gyroscope) of a chip type.
//
// Coefficient ranges are stated in physical units so that the same chip can
// be simulated with raw-count or SI outputs:
//   k_*    : relative to nominal (c0 center 1; c1 in 1/°C, c2 in 1/°C^2, ...),
//   b_*    : SI input units (m/s^2 or rad/s, per °C^n),
//   alpha_*: rad (per °C^n).
// In count mode a unit's k coefficients are nominal_counts_per_si times these,
// and its b coefficients nominal_counts_per_si times these (counts).
struct ChipSensorModel {
  // Nominal sensitivity [counts per m/s^2 or counts per rad/s].
  double nominal_counts_per_si = 1;
  std::array<std::array<CoeffRange, 4>, kNumParams> coeffs{};
  // White noise density per axis [SI units / sqrt(Hz)], Allan convention:
  // a sample taken at rate f_s has standard deviation density * sqrt(f_s),
  // and the Allan deviation of the white part is density / sqrt(tau).
  Eigen::Vector3d noise_density_si = Eigen::Vector3d::Zero();
  // Output register range [counts]; outputs are clamped to it.
  double min_counts = -32768;
  double max_counts = 32767;
};

struct ChipModel {
  std::string name;                       // written as "# sensor:" in the log
  std::array<ChipSensorModel, 2> sensor;  // index by Sensor
};

// ADXL345 (full resolution, ±16 g) + ITG-3200 (±2000 °/s), the seed paper's IMU,
// with magnitudes from their datasheets:
//   accel: 256 LSB/g ±1 %, sensitivity drift up to ±0.01 %/°C (+ small c2, c3);
//          zero-g offset up to ±35 mg (x, y) / ±40 mg (z), drift up to
//          ±0.4 / ±1.2 mg/°C (+ c2 up to 0.004 / 0.01 mg/°C^2, c3 up to
//          2e-5 / 5e-5 mg/°C^3); misalignment up to ±0.5°, drift up to
//          ±1e-5 rad/°C; noise 290 µg/√Hz (x, y), 430 µg/√Hz (z);
//          register -4096..4095 (13-bit two's complement).
//   gyro:  14.375 LSB/(°/s) ±2 %, drift up to ±0.03 %/°C (+ c2 up to 2e-6/°C^2,
//          c3 up to 1e-8/°C^3); zero-rate offset up to ±5 °/s with drift
//          0.03..0.07 (°/s)/°C, curvature c2 of 1e-4..3e-4 (°/s)/°C^2 and c3
//          of 1e-6..3e-6 (°/s)/°C^3 (so 0.2..1 °/s each at 60 °C from 25 °C);
//          misalignment as the accelerometer; noise 0.03 (°/s)/√Hz;
//          register -32768..32767 (16-bit).
// "g" in the LSB/g and mg figures is standard gravity 9.80665 m/s^2.
ChipModel Adxl345Itg3200();

// Draws one unit from `chip` with a fixed seed (same seed, same unit). The
// result has t_ref_c = 25, units "counts" (or "m/s^2" / "rad/s" when
// `si_units`; then K is 1 ± errors and b is in SI units), the noise density in
// output units / sqrt(Hz), the given gravity and rate, and no plateaus.
TruthArtifact DrawTruth(const ChipModel& chip, uint64_t seed, bool si_units, double gravity_mps2,
                        double rate_hz);

// Per-unit scale that turns a ChipSensorModel coefficient range into the
// output units of a drawn TruthArtifact (see ChipSensorModel).
double CoeffScale(const ChipSensorModel& sensor, int param, bool si_units);

// Output units written for a sensor: "counts", or "m/s^2" / "rad/s" in SI mode.
const char* OutputUnitName(Sensor sensor, bool si_units);

// What the chip's output stage does after the analog model: round to integer
// counts (count mode only) and clamp to the register range.
struct OutputStage {
  std::array<bool, 2> round_to_integer{true, true};
  std::array<double, 2> min_output{-4096, -32768};  // output units
  std::array<double, 2> max_output{4095, 32767};    // output units
};

// The output stage of `chip`: in SI mode no rounding, and the register limits
// divided by the nominal sensitivity.
OutputStage MakeOutputStage(const ChipModel& chip, bool si_units);

// True when the TruthArtifact's units say SI outputs (not "counts").
bool TruthIsSi(const TruthArtifact& truth);

// Per-sample noise standard deviation [output units] at `rate_hz`:
// density * sqrt(rate_hz) (Allan convention, see ChipSensorModel).
Eigen::Vector3d NoiseSigmaPerSample(const TruthArtifact& truth, Sensor sensor, double rate_hz);

}  // namespace chambercal
