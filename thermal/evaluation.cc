#include "thermal/evaluation.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "thermal/compensator.h"
#include "thermal/joint_fit.h"

namespace chambercal {

std::vector<Eigen::Vector3d> RepresentativeInputs(double magnitude) {
  std::vector<Eigen::Vector3d> out;
  for (int axis = 0; axis < 3; ++axis) {
    for (double sign : {1.0, -1.0}) out.push_back(sign * magnitude * Eigen::Vector3d::Unit(axis));
  }
  return out;
}

AccuracyCurve CompareWithTruth(const ThermalModel& model, const TruthArtifact& truth, Sensor sensor,
                               const AccuracyOptions& options) {
  if (!(options.step_c > 0) || !(model.t_max_c >= model.t_min_c)) {
    throw Error(ErrorKind::kUsage, "accuracy grid needs step_c > 0 and a model range");
  }
  constexpr double kRadPerDeg = 3.14159265358979323846 / 180.0;
  const double g = options.gravity_mps2 > 0 ? options.gravity_mps2 : truth.gravity_mps2;
  AccuracyCurve c;
  c.sensor = sensor;
  c.inputs = RepresentativeInputs(sensor == Sensor::kAccel ? g : options.rate_dps * kRadPerDeg);
  const int steps =
      static_cast<int>(std::floor((model.t_max_c - model.t_min_c) / options.step_c + 1e-9));
  for (int i = 0; i <= steps; ++i) c.temp_c.push_back(model.t_min_c + i * options.step_c);
  if (c.temp_c.back() < model.t_max_c - 1e-9) c.temp_c.push_back(model.t_max_c);
  const Compensator comp(model);
  for (double t : c.temp_c) {
    SensorParams truth_params = truth.Evaluate(sensor, t);
    if (options.upper_triangular_gauge) truth_params = UpperTriangularGauge(truth_params);
    std::vector<Eigen::Vector3d> err, sig;
    for (const Eigen::Vector3d& s : c.inputs) {
      const Eigen::Vector3d raw = truth_params.Predict(s);
      err.push_back(comp.Apply(sensor, raw, t) - s);
      sig.push_back(comp.ApplyCovariance(sensor, raw, t).diagonal().cwiseMax(0).cwiseSqrt());
    }
    c.error.push_back(err);
    c.sigma.push_back(sig);
  }
  return c;
}

Eigen::Vector3d AccuracyCurve::RmsError() const {
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  double n = 0;
  for (const auto& row : error) {
    for (const auto& e : row) {
      s += e.cwiseAbs2();
      ++n;
    }
  }
  return n > 0 ? Eigen::Vector3d((s / n).cwiseSqrt()) : s;
}

}  // namespace chambercal
