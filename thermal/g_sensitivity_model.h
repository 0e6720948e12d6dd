// The sweep's gyroscope g-sensitivity as a function of temperature.
//
// Each entry of K_g (fit/g_sensitivity.h) from the plateau fits that
// estimated it is regressed on the plateau temperature exactly as the 12
// parameters are (thermal_fit.h): a weighted polynomial fit with the
// plateau's sigma, the order chosen by ThermalOptions' criterion (or
// fixed_order: 0 for a constant model), the coefficient covariance inflated
// by chi2/dof when the scatter exceeds the error bars. The cross-entry
// coefficient covariance is not kept (each polynomial carries its own).
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "core/artifacts.h"
#include "thermal/thermal_fit.h"

namespace chambercal {

struct SweepGSensitivity {
  std::array<ParamPolynomial, kNumGSensitivity> polys;
  int plateaus = 0;  // plateau fits that estimated K_g
};

// nullopt when no gyroscope fit of `plateaus` estimated K_g.
std::optional<SweepGSensitivity> RegressGSensitivity(
    const ThermalOptions& options, const std::vector<const PlateauFit*>& plateaus);

}  // namespace chambercal
