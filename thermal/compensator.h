// Per-sample compensation with a thermal model: the class a C++ user links
// against and calls for every sample.
#pragma once

#include <Eigen/Core>

#include "core/artifacts.h"

namespace chambercal {

class Compensator {
 public:
  explicit Compensator(ThermalModel model);

  // Calibrated value in the platform frame, SI units (m/s^2 or rad/s), of a
  // raw output `raw` (the log's units) at sensor temperature temp_c.
  // Outside the model's validity range the temperature is clamped to it and
  // *clamped (if non-null) is set: the model is never extrapolated silently.
  Eigen::Vector3d Apply(Sensor sensor, const Eigen::Vector3d& raw, double temp_c,
                        bool* clamped = nullptr) const;

  const ThermalModel& model() const { return model_; }

 private:
  ThermalModel model_;
};

}  // namespace chambercal
