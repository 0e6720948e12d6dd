#include "thermal/compensator.h"

#include <algorithm>

namespace chambercal {

Compensator::Compensator(ThermalModel model) : model_(std::move(model)) {}

Eigen::Vector3d Compensator::Apply(Sensor sensor, const Eigen::Vector3d& raw, double temp_c,
                                   bool* clamped) const {
  const double t = std::clamp(temp_c, model_.t_min_c, model_.t_max_c);
  if (clamped) *clamped = t != temp_c;
  return model_.Evaluate(sensor, t).Correct(raw);
}

}  // namespace chambercal
