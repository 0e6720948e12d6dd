#include "thermal/g_sensitivity_model.h"

#include <algorithm>
#include <cmath>

#include "thermal/order_selection.h"

namespace chambercal {

std::optional<SweepGSensitivity> RegressGSensitivity(
    const ThermalOptions& options, const std::vector<const PlateauFit*>& plateaus) {
  std::vector<const GSensitivityFit*> fits;
  std::vector<double> dt;
  for (const PlateauFit* p : plateaus) {
    const GSensitivityFit& g = p->sensor[static_cast<int>(Sensor::kGyro)].g_sensitivity;
    if (g.use != GSensitivityUse::kEstimated) continue;
    fits.push_back(&g);
    dt.push_back(p->temp_c - options.t_ref_c);
  }
  if (fits.empty()) return std::nullopt;
  const int n = static_cast<int>(fits.size());
  const int max_order = std::max(0, std::min(options.max_order, n - 2));
  SweepGSensitivity out;
  out.plateaus = n;
  for (int i = 0; i < kNumGSensitivity; ++i) {
    std::vector<double> y, sd;
    for (const GSensitivityFit* g : fits) {
      y.push_back(g->k_g(i / 3, i % 3));
      sd.push_back(std::sqrt(std::max(0.0, g->covariance(i, i))));
    }
    const int order = options.fixed_order >= 0 ? std::min(options.fixed_order, n - 1)
                                               : thermal_internal::SelectTwoStageOrder(
                                                     options.criterion, dt, y, sd, max_order);
    ParamPolynomial poly = FitPolynomial(dt, y, sd, order, options.inflate_by_chi2);
    poly.loo_rms = n >= order + 2 ? LeaveOneOutRms(dt, y, sd, order, nullptr) : 0;
    out.polys[i] = std::move(poly);
  }
  return out;
}

}  // namespace chambercal
