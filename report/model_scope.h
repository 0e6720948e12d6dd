// What the datasheet says of an offsets-only model (model.json "scope",
// thermal/offsets_model.h): which parameters the log calibrated, and no
// PASS for those it did not.
#pragma once

#include <string>
#include <vector>

#include "core/artifacts.h"
#include "report/limits.h"

namespace chambercal::report {

// One line per sensor for a model with a scope, e.g. "accel: offsets drift
// calibrated (level not calibrated); scales and misalignments nominal, not
// calibrated"; empty for a fully calibrated model.
std::vector<std::string> ModelScopeLines(const ThermalModel& model);

// Turns the checks of quantities the model did not calibrate into
// kNotEvaluated with the reason as detail: sensitivity and misalignment
// checks when k or alpha are nominal or from a base model, the bias at T_ref
// when only the offsets' drift was calibrated, and the residual RMS (an
// offsets fit has no poses of known input). No-op without a scope.
void ApplyModelScope(const ThermalModel& model, std::vector<Check>* checks);

}  // namespace chambercal::report
