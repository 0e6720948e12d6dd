#include "datasets/chamber.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/error.h"

namespace chambercal {
namespace {

// The command-line flag of an options field (see app/simulate_command.cc).
std::string FlagOf(const std::string& field) {
  if (field == "setpoints_c") return "--plateaus";
  if (field == "gravity_mps2") return "--gravity";
  std::string flag = "--" + field;
  for (char& c : flag) c = c == '_' ? '-' : c;
  return flag;
}

void Require(bool ok, const std::string& field, const std::string& what) {
  if (!ok) {
    throw Error(ErrorKind::kUsage, field + " " + what, "give " + FlagOf(field) + " a valid value");
  }
}

}  // namespace

void CheckChamberOptions(const ChamberOptions& o) {
  Require(!o.setpoints_c.empty(), "setpoints_c", "is empty");
  for (double s : o.setpoints_c) {
    Require(std::isfinite(s) && s > -273.15, "setpoints_c",
            "has a value that is not a temperature");
  }
  Require(!o.start_c || std::isfinite(*o.start_c), "start_c", "must be finite");
  Require(std::isfinite(o.ramp_c_per_min) && o.ramp_c_per_min > 0, "ramp_c_per_min", "must be > 0");
  Require(std::isfinite(o.sensor_lag_s) && o.sensor_lag_s >= 0, "sensor_lag_s", "must be >= 0");
  Require(std::isfinite(o.self_heating_c), "self_heating_c", "must be finite");
  Require(std::isfinite(o.self_heating_tau_s) && o.self_heating_tau_s >= 0, "self_heating_tau_s",
          "must be >= 0");
  Require(std::isfinite(o.settle_c_per_min) && o.settle_c_per_min > 0, "settle_c_per_min",
          "must be > 0");
  Require(std::isfinite(o.min_soak_s) && o.min_soak_s >= 0, "min_soak_s", "must be >= 0");
  Require(std::isfinite(o.max_soak_s) && o.max_soak_s >= o.min_soak_s, "max_soak_s",
          "must be >= min_soak_s");
}

ChamberThermal::ChamberThermal(const ChamberOptions& options, double rate_hz)
    : options_(options), h_s_(1.0 / rate_hz) {
  CheckChamberOptions(options_);
  lag_decay_ = options_.sensor_lag_s > 0 ? std::exp(-h_s_ / options_.sensor_lag_s) : 0.0;
  heat_decay_ =
      options_.self_heating_tau_s > 0 ? std::exp(-h_s_ / options_.self_heating_tau_s) : 0.0;
  chamber_c_ = options_.start_c.value_or(options_.setpoints_c.front());
  target_c_ = chamber_c_;
  case_c_ = chamber_c_;
  heat_c_ = options_.self_heating_tau_s > 0 ? 0.0 : options_.self_heating_c;
}

void ChamberThermal::AdvanceCase(double chamber0, double slope, double duration_s) {
  if (duration_s <= 0) return;
  if (options_.sensor_lag_s <= 0) {
    case_c_ = chamber0 + slope * duration_s;
    return;
  }
  // Exact solution of x' = (u0 + slope t - x) / tau over `duration_s`.
  const double tau = options_.sensor_lag_s;
  const double decay = duration_s == h_s_ ? lag_decay_ : std::exp(-duration_s / tau);
  const double u1 = chamber0 + slope * duration_s;
  case_c_ = u1 - slope * tau + (case_c_ - chamber0 + slope * tau) * decay;
}

void ChamberThermal::Step() {
  const double ramp_c_per_s = options_.ramp_c_per_min / 60.0;
  const double gap = target_c_ - chamber_c_;
  if (gap == 0) {
    AdvanceCase(chamber_c_, 0, h_s_);
  } else {
    const double slope = gap > 0 ? ramp_c_per_s : -ramp_c_per_s;
    const double t_reach = std::abs(gap) / ramp_c_per_s;
    if (t_reach >= h_s_) {
      AdvanceCase(chamber_c_, slope, h_s_);
      chamber_c_ += slope * h_s_;
      if (t_reach == h_s_) chamber_c_ = target_c_;
    } else {
      // The chamber reaches its setpoint inside this interval.
      AdvanceCase(chamber_c_, slope, t_reach);
      chamber_c_ = target_c_;
      AdvanceCase(chamber_c_, 0, h_s_ - t_reach);
    }
  }
  heat_c_ = options_.self_heating_c + (heat_c_ - options_.self_heating_c) * heat_decay_;
}

double ChamberThermal::SensorRateCPerS() const {
  double rate = 0;
  if (options_.sensor_lag_s > 0) {
    rate += (chamber_c_ - case_c_) / options_.sensor_lag_s;
  } else if (!AtTarget()) {
    rate += (target_c_ > chamber_c_ ? 1 : -1) * options_.ramp_c_per_min / 60.0;
  }
  if (options_.self_heating_tau_s > 0) {
    rate += (options_.self_heating_c - heat_c_) / options_.self_heating_tau_s;
  }
  return rate;
}

}  // namespace chambercal
