#include "report/model_scope.h"

namespace chambercal::report {
namespace {

// The one scope of parameters [first, first + count) when they share it,
// else kCalibrated (mixed scopes are not written by any stage).
ParamScope GroupScope(const ThermalModel& m, Sensor s, int first, int count) {
  const auto& scope = (*m.scope)[static_cast<int>(s)];
  for (int i = first + 1; i < first + count; ++i) {
    if (scope[i] != scope[first]) return ParamScope::kCalibrated;
  }
  return scope[first];
}

std::string ScopeText(ParamScope s) {
  switch (s) {
    case ParamScope::kCalibrated:
      return "calibrated";
    case ParamScope::kDrift:
      return "drift calibrated (level not observable in one orientation, from the reference)";
    case ParamScope::kBaseModel:
      return "from the base model (not calibrated by this log)";
    case ParamScope::kNominal:
      return "nominal, not calibrated";
  }
  return "";
}

bool StartsWith(const std::string& s, const std::string& prefix) {
  return s.compare(0, prefix.size(), prefix) == 0;
}

void NotEvaluated(Check* c, const std::string& why) {
  c->status = CheckStatus::kNotEvaluated;
  c->detail = why;
}

}  // namespace

std::vector<std::string> ModelScopeLines(const ThermalModel& model) {
  std::vector<std::string> out;
  if (!model.scope) return out;
  for (Sensor s : kSensors) {
    const ParamScope b = GroupScope(model, s, kBx, 3);
    // A still gyroscope reads Earth's rate (7.292e-5 rad/s = 0.0042 deg/s,
    // projected by an unknown heading) as offset.
    const std::string earth = s == Sensor::kGyro && b == ParamScope::kCalibrated
                                  ? " (absolute; Earth's rate, up to 0.0042 °/s, stays in them)"
                                  : "";
    out.push_back(std::string(SensorName(s)) + " (offsets-only ramp model): offsets " +
                  ScopeText(b) + earth + "; scales " + ScopeText(GroupScope(model, s, kKx, 3)) +
                  "; misalignments " + ScopeText(GroupScope(model, s, kAlphaXY, 6)));
  }
  return out;
}

void ApplyModelScope(const ThermalModel& model, std::vector<Check>* checks) {
  if (!model.scope) return;
  for (Check& c : *checks) {
    Sensor s;
    if (!ParseSensorName(c.sensor, &s)) continue;
    const ParamScope k = GroupScope(model, s, kKx, 3), b = GroupScope(model, s, kBx, 3),
                     alpha = GroupScope(model, s, kAlphaXY, 6);
    if (StartsWith(c.name, "sensitivity") && k != ParamScope::kCalibrated) {
      NotEvaluated(&c, "scales " + ScopeText(k));
    } else if (StartsWith(c.name, "misalignment") && alpha != ParamScope::kCalibrated) {
      NotEvaluated(&c, "misalignments " + ScopeText(alpha));
    } else if (StartsWith(c.name, "bias at") && b == ParamScope::kDrift) {
      NotEvaluated(&c, "offsets " + ScopeText(b));
    } else if (StartsWith(c.name, "residual RMS")) {
      NotEvaluated(&c, "offsets-only fit: no poses of known input");
    }
  }
}

}  // namespace chambercal::report
