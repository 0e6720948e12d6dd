// Temperature of the chamber air and of the sensor die.
//
// The chamber air ramps linearly at a set rate between setpoints and holds
// them exactly. The sensor's package follows the air as a first-order lag,
//   d(case)/dt = (chamber - case) / sensor_lag_s,
// and the die sits above the package by a self-heating offset that builds up
// from power-on (t = 0) with its own time constant,
//   heat(t) = self_heating_c * (1 - exp(-t / self_heating_tau_s)),
// so sensor_c = case + heat. Both are integrated exactly for an input that is
// linear over each sample interval.
#pragma once

#include <optional>
#include <vector>

namespace chambercal {

struct ChamberOptions {
  // Chamber setpoints in visiting order [°C]; one plateau (soak + tumble) each.
  std::vector<double> setpoints_c = {-40, -15, 10, 35, 60, 85};
  // Chamber and sensor temperature at t = 0 [°C] (unit soaked, just powered
  // on); unset: the first setpoint, so the sweep starts with a soak.
  std::optional<double> start_c;
  // Chamber ramp rate between setpoints [°C/min], > 0.
  double ramp_c_per_min = 5.0;
  // Time constant of the sensor package following the chamber air [s]; 0: none.
  double sensor_lag_s = 60.0;
  // Steady self-heating of the die above the package [°C].
  double self_heating_c = 2.0;
  // Time constant of the self-heating build-up from power-on [s]; 0: immediate.
  double self_heating_tau_s = 180.0;
  // The fixture starts a plateau once |d(sensor_c)/dt| < settle_c_per_min
  // (noise-free model rate) and the chamber has held its setpoint for
  // min_soak_s [°C/min].
  double settle_c_per_min = 0.05;
  // Shortest soak after the chamber reaches its setpoint [s].
  double min_soak_s = 60.0;
  // Longest soak [s]: when the sensor has not settled by then, the plateau
  // starts anyway and the summary carries a warning.
  double max_soak_s = 3600.0;
};

// Validates options (throws chambercal::Error kUsage naming the field).
void CheckChamberOptions(const ChamberOptions& options);

class ChamberThermal {
 public:
  ChamberThermal(const ChamberOptions& options, double rate_hz);

  // The setpoint the chamber ramps to from its current temperature.
  void SetTarget(double setpoint_c) { target_c_ = setpoint_c; }
  // Advances by one sample interval.
  void Step();

  double chamber_c() const { return chamber_c_; }
  double sensor_c() const { return case_c_ + heat_c_; }
  bool AtTarget() const { return chamber_c_ == target_c_; }
  // d(sensor_c)/dt [°C/s] from the model (no noise).
  double SensorRateCPerS() const;

 private:
  void AdvanceCase(double chamber0, double slope, double duration_s);

  ChamberOptions options_;
  double h_s_;
  double lag_decay_;   // exp(-h / sensor_lag_s)
  double heat_decay_;  // exp(-h / self_heating_tau_s)
  double target_c_;
  double chamber_c_;
  double case_c_;
  double heat_c_ = 0;
};

}  // namespace chambercal
