#include "report/quantities.h"

#include <algorithm>
#include <cmath>

namespace chambercal::report {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

bool Finite(double v) { return std::isfinite(v); }

// v / d, NaN when d is zero or either is not finite.
double Div(double v, double d) {
  if (!Finite(v) || !Finite(d) || d == 0) return kNaN;
  return v / d;
}

// Datasheet sensitivity [out/g or out/(°/s)] from k [out per SI unit].
double SensitivityDisplay(Sensor s, double k) {
  return s == Sensor::kAccel ? k * kStandardGravity : k / kRadToDeg;
}

double CoeffSigma(const ParamPolynomial& p, int i) {
  if (p.covariance.rows() <= i || p.covariance.cols() <= i) return kNaN;
  return std::sqrt(std::max(0.0, p.covariance(i, i)));
}

double Coeff(const ParamPolynomial& p, size_t i) { return i < p.coeffs.size() ? p.coeffs[i] : 0.0; }

// 26 unit directions: faces, edges, corners of a cube.
std::vector<Eigen::Vector3d> Directions() {
  std::vector<Eigen::Vector3d> out;
  for (int x = -1; x <= 1; ++x) {
    for (int y = -1; y <= 1; ++y) {
      for (int z = -1; z <= 1; ++z) {
        if (x == 0 && y == 0 && z == 0) continue;
        out.push_back(Eigen::Vector3d(x, y, z).normalized());
      }
    }
  }
  return out;
}

// max_u |Correct_c(Predict_truth(m u)) - m u| in SI units.
double WorstError(const SensorParams& truth, const SensorParams& correction, double magnitude) {
  static const std::vector<Eigen::Vector3d> kDirs = Directions();
  double worst = 0;
  for (const Eigen::Vector3d& u : kDirs) {
    const Eigen::Vector3d s = magnitude * u;
    const Eigen::Vector3d e = correction.Correct(truth.Predict(s)) - s;
    worst = std::max(worst, e.norm());
  }
  return worst;
}

double Rms(const std::vector<double>& v) {
  double s = 0;
  int n = 0;
  for (double x : v) {
    if (!Finite(x)) continue;
    s += x * x;
    ++n;
  }
  return n ? std::sqrt(s / n) : kNaN;
}

double Worst(const std::vector<double>& v) {
  double w = kNaN;
  for (double x : v) {
    if (Finite(x)) w = Finite(w) ? std::max(w, x) : x;
  }
  return w;
}

double ReferenceRateDps(const QuantityOptions& opt, const PlateausArtifact* plateaus) {
  if (opt.reference_rate_dps > 0) return opt.reference_rate_dps;
  double r = 0;
  if (plateaus != nullptr) {
    for (const Pose& p : plateaus->plan.poses) r = std::max(r, p.rate_dps.norm());
  }
  return r > 0 ? r : 100.0;
}

void FillUnits(Sensor s, const std::string& out_unit, SensorQuantities* q) {
  const bool counts = out_unit == "counts" || out_unit.empty();
  if (s == Sensor::kAccel) {
    q->sensitivity_unit = counts ? "LSB/g" : "(" + out_unit + ")/g";
    q->bias_unit = "mg";
    q->bias_tempco_unit = "mg/°C";
    q->density_unit = "µg/√Hz";
    q->random_walk_unit = "(m/s)/√h";
    q->instability_unit = "µg";
    q->error_unit = "mg";
  } else {
    q->sensitivity_unit = counts ? "LSB/(°/s)" : "(" + out_unit + ")/(°/s)";
    q->bias_unit = "°/s";
    q->bias_tempco_unit = "(°/s)/°C";
    q->density_unit = "(°/s)/√Hz";
    q->random_walk_unit = "°/√h";
    q->instability_unit = "°/h";
    q->error_unit = "°/s";
  }
}

// Output units -> µg (accel) or °/h (gyro): the Allan deviation's unit.
double OutputToAllanUnit(Sensor s, double v, double k) {
  const double si = Div(v, k);
  return s == Sensor::kAccel ? si / kStandardGravity * 1e6 : si * kRadToDeg * 3600;
}

// SensorQuantities::g_sensitivity_max of the gyroscope.
void SetGSensitivity(const ThermalModel& model, SensorQuantities* q) {
  if (!model.g_sensitivity) return;
  const SensorParams gyro = model.Evaluate(Sensor::kGyro, model.t_ref_c);
  GSensitivityMatrix cov = GSensitivityMatrix::Zero();
  for (int i = 0; i < kNumGSensitivity; ++i) {
    cov(i, i) = std::pow(CoeffSigma((*model.g_sensitivity)[i], 0), 2);
  }
  const Eigen::Matrix3d g = GSensitivityDpsPerG(model.GSensitivityAt(model.t_ref_c), gyro);
  const GSensitivityMatrix g_cov = GSensitivityCovDpsPerG(cov, gyro);
  const int worst = LargestGSensitivityEntry(g);
  q->g_sensitivity_max = {g(worst / 3, worst % 3), std::sqrt(g_cov(worst, worst))};
  q->g_sensitivity_entry = GSensitivityNames()[worst];
}

}  // namespace

double SiToDisplay(Sensor sensor, double v_si) {
  return sensor == Sensor::kAccel ? v_si / kStandardGravity * 1000 : v_si * kRadToDeg;
}

double OutputToDisplay(Sensor sensor, double v_out, double k) {
  return SiToDisplay(sensor, Div(v_out, k));
}

std::string ResidualUnitLabel(const std::string& unit) {
  if (unit == "deg/s") return "°/s";
  if (unit == "deg") return "°";
  return unit;
}

UnitQuantities ComputeQuantities(const ThermalModel& model, const FitArtifact* fit,
                                 const PlateausArtifact* plateaus, const QuantityOptions& options) {
  UnitQuantities u;
  u.unit_id = model.unit_id;
  u.t_ref_c = model.t_ref_c;
  u.t_min_c = model.t_min_c;
  u.t_max_c = model.t_max_c;
  if (model.t_ref_c < model.t_min_c || model.t_ref_c > model.t_max_c) {
    u.warnings.push_back("the reference temperature lies outside the model's validity range");
  }
  const double rate_dps = ReferenceRateDps(options, plateaus);

  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    SensorQuantities& q = u.sensor[si];
    q.sensor = s;
    FillUnits(s, model.units[si], &q);
    q.reference_input = s == Sensor::kAccel ? kStandardGravity : rate_dps;
    const auto& poly = model.params[si];
    for (int i = 0; i < kNumParams; ++i) q.order[i] = poly[i].order;
    if (s == Sensor::kGyro) SetGSensitivity(model, &q);

    // ---- model at T_ref and slopes
    for (int a = 0; a < 3; ++a) {
      const ParamPolynomial& pk = poly[kKx + a];
      const ParamPolynomial& pb = poly[kBx + a];
      const double k0 = Coeff(pk, 0);
      const double zero = options.zero_counts[si][a];
      q.sensitivity[a] = {SensitivityDisplay(s, k0), SensitivityDisplay(s, CoeffSigma(pk, 0))};
      q.sensitivity_slope_ppm[a] = {Div(Coeff(pk, 1), k0) * 1e6,
                                    pk.order >= 1 ? Div(CoeffSigma(pk, 1), k0) * 1e6 : kNaN};
      q.bias[a] = {OutputToDisplay(s, Coeff(pb, 0) - zero, k0),
                   std::fabs(OutputToDisplay(s, CoeffSigma(pb, 0), k0))};
      q.bias_slope[a] = {
          OutputToDisplay(s, Coeff(pb, 1), k0),
          pb.order >= 1 ? std::fabs(OutputToDisplay(s, CoeffSigma(pb, 1), k0)) : kNaN};
      q.loo_rms[kKx + a] = Div(pk.loo_rms, k0) * 1e6;
      q.loo_rms[kBx + a] = std::fabs(OutputToDisplay(s, pb.loo_rms, k0));
      // Box method over the validity range.
      const double t0 = model.t_min_c, t1 = model.t_max_c;
      if (t1 > t0 && options.box_samples >= 2) {
        double kmin = INFINITY, kmax = -INFINITY, bmin = INFINITY, bmax = -INFINITY;
        for (int j = 0; j < options.box_samples; ++j) {
          const double t = t0 + (t1 - t0) * j / (options.box_samples - 1);
          const double dt = t - model.t_ref_c;
          const double k = pk.Evaluate(dt);
          const double b = OutputToDisplay(s, pb.Evaluate(dt) - zero, k);
          kmin = std::min(kmin, k);
          kmax = std::max(kmax, k);
          bmin = std::min(bmin, b);
          bmax = std::max(bmax, b);
        }
        q.sensitivity_box_ppm[a] = Div(kmax - kmin, std::fabs(k0) * (t1 - t0)) * 1e6;
        q.bias_box[a] = (bmax - bmin) / (t1 - t0);
      }
    }
    for (int j = 0; j < 6; ++j) {
      const ParamPolynomial& pa = poly[kAlphaXY + j];
      q.alpha_mrad[j] = {Coeff(pa, 0) * 1e3, CoeffSigma(pa, 0) * 1e3};
      q.alpha_slope_urad[j] = {Coeff(pa, 1) * 1e6, pa.order >= 1 ? CoeffSigma(pa, 1) * 1e6 : kNaN};
      q.loo_rms[kAlphaXY + j] = pa.loo_rms * 1e3;
    }

    // ---- per-plateau fits
    if (fit != nullptr) {
      const SensorParams fixed = model.Evaluate(s, model.t_ref_c);
      const double magnitude = s == Sensor::kAccel ? kStandardGravity : rate_dps / kRadToDeg;
      std::vector<double> test, train, raw_test, raw_train, comp, fix;
      for (const PlateauFit& pf : fit->plateaus) {
        const SensorFit& f = pf.sensor[si];
        PlateauQuantities pq;
        pq.plateau = pf.plateau;
        pq.temp_c = pf.temp_c;
        pq.direction = pf.direction;
        pq.status = f.status;
        pq.converged = f.converged;
        pq.iterations = f.iterations;
        pq.cost = f.cost;
        if (f.p_value >= 0) {
          pq.p_value = f.p_value;
          pq.inconsistent = f.status == kStatusInconsistent;
          pq.consistency = ConsistencyText(f);
        }
        pq.nonlinearity = f.nonlinearity;
        if (!f.residual_unit.empty()) {
          pq.rms_unit = ResidualUnitLabel(f.residual_unit);
          pq.rms_train = f.rms_train;
          pq.rms_test = f.rms_test;
          pq.rms_raw_train = f.rms_raw_train;
          pq.rms_raw_test = f.rms_raw_test;
        } else {
          pq.rms_unit = q.error_unit;
          pq.rms_train = SiToDisplay(s, f.rms_train_si);
          pq.rms_test = SiToDisplay(s, f.rms_test_si);
          pq.rms_raw_train = SiToDisplay(s, f.rms_raw_train_si);
          pq.rms_raw_test = SiToDisplay(s, f.rms_raw_test_si);
        }
        if (std::none_of(f.residuals.begin(), f.residuals.end(),
                         [](const PoseResidual& r) { return !r.train; })) {
          pq.test_is_cv = f.rms_cv_si >= 0;
          pq.rms_test = !pq.test_is_cv             ? kNaN
                        : !f.residual_unit.empty() ? f.rms_cv
                                                   : SiToDisplay(s, f.rms_cv_si);
          pq.rms_raw_test = kNaN;
          q.test_is_cv |= pq.test_is_cv;
        }
        const SensorParams truth = SensorParams::FromVector(f.params);
        const bool usable = f.converged && f.params.allFinite() && (truth.k.array() != 0).all();
        if (usable) {
          pq.error_compensated =
              SiToDisplay(s, WorstError(truth, model.Evaluate(s, pf.temp_c), magnitude));
          pq.error_fixed = SiToDisplay(s, WorstError(truth, fixed, magnitude));
          ++q.plateaus_converged;
          if (q.rms_unit.empty()) q.rms_unit = pq.rms_unit;
          test.push_back(pq.rms_test);
          train.push_back(pq.rms_train);
          raw_test.push_back(pq.rms_raw_test);
          raw_train.push_back(pq.rms_raw_train);
          comp.push_back(pq.error_compensated);
          fix.push_back(pq.error_fixed);
        }
        q.plateaus.push_back(pq);
      }
      q.rms_test_worst = Worst(test);
      q.rms_train_worst = Worst(train);
      q.rms_test_all = Rms(test);
      q.rms_train_all = Rms(train);
      q.rms_raw_test_all = Rms(raw_test);
      q.rms_raw_train_all = Rms(raw_train);
      q.error_compensated_worst = Worst(comp);
      q.error_fixed_worst = Worst(fix);
    }

    // ---- noise
    if (plateaus != nullptr) {
      std::vector<double> dens, inst;
      for (const Plateau& p : plateaus->plateaus) {
        if (!p.noise) continue;
        const AllanCurve& c = p.noise->sensor[si];
        const SensorParams at = model.Evaluate(s, p.temp_c);
        NoiseQuantities nq;
        nq.plateau = p.index;
        nq.temp_c = p.temp_c;
        nq.tau_s = c.tau_s;
        for (int a = 0; a < 3; ++a) {
          const double k = at.k[a];
          // Zero means "not estimated" (an artifact never holds a zero noise).
          const double wnd = c.white_noise_density[a] > 0 ? c.white_noise_density[a] : kNaN;
          const double bi = c.bias_instability[a] > 0 ? c.bias_instability[a] : kNaN;
          const double density_si = Div(wnd, k);  // SI/√Hz
          if (s == Sensor::kAccel) {
            nq.density[a] = std::fabs(density_si) / kStandardGravity * 1e6;
            nq.random_walk[a] = std::fabs(density_si) * 60;  // (m/s²)/√Hz = (m/s)/√s -> (m/s)/√h
          } else {
            nq.density[a] = std::fabs(density_si) * kRadToDeg;
            nq.random_walk[a] = std::fabs(density_si) * kRadToDeg * 60;  // °/√s -> °/√h
          }
          nq.bias_instability[a] = std::fabs(OutputToAllanUnit(s, bi, k));
          for (double v : c.adev[a]) nq.adev[a].push_back(std::fabs(OutputToAllanUnit(s, v, k)));
          dens.push_back(nq.density[a]);
          inst.push_back(nq.bias_instability[a]);
        }
        q.noise.push_back(std::move(nq));
      }
      q.density_worst = Worst(dens);
      q.instability_worst = Worst(inst);
    }
  }
  return u;
}

}  // namespace chambercal::report
