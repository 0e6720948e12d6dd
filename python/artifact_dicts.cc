#include "python/artifact_dicts.h"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <functional>

namespace py = pybind11;

namespace chambercal::python {
namespace {

using Rows3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

py::array_t<double> Array(const std::vector<double>& v) {
  return py::array_t<double>(static_cast<py::ssize_t>(v.size()), v.data());
}

template <typename T>
py::array_t<T> Column(size_t n, const std::function<T(size_t)>& at) {
  py::array_t<T> out(static_cast<py::ssize_t>(n));
  auto w = out.template mutable_unchecked<1>();
  for (size_t i = 0; i < n; ++i) w(static_cast<py::ssize_t>(i)) = at(i);
  return out;
}

// (N, 3) array of the vectors at(0), ..., at(n - 1).
py::array Vectors(size_t n, const std::function<Eigen::Vector3d(size_t)>& at) {
  Rows3 m(static_cast<Eigen::Index>(n), 3);
  for (size_t i = 0; i < n; ++i) m.row(static_cast<Eigen::Index>(i)) = at(i).transpose();
  return py::cast(m);
}

// (N, 3, 3) array of the matrices at(0), ..., at(n - 1).
py::array Matrices(size_t n, const std::function<Eigen::Matrix3d(size_t)>& at) {
  py::array_t<double> out({static_cast<py::ssize_t>(n), py::ssize_t{3}, py::ssize_t{3}});
  auto w = out.mutable_unchecked<3>();
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Matrix3d c = at(i);
    for (int r = 0; r < 3; ++r) {
      for (int k = 0; k < 3; ++k) w(static_cast<py::ssize_t>(i), r, k) = c(r, k);
    }
  }
  return out;
}

py::dict ParamDict(const ParamVector& v) {
  py::dict d;
  for (int i = 0; i < kNumParams; ++i) d[ParamNames()[i]] = v[i];
  return d;
}

py::dict Units(const std::array<std::string, 2>& units) {
  py::dict d;
  for (Sensor s : kSensors) d[SensorName(s)] = units[static_cast<int>(s)];
  return d;
}

// ---------------------------------------------------------------- plateaus
py::dict PosesDict(const std::vector<PoseStats>& p) {
  const size_t n = p.size();
  py::dict d;
  d["pose"] = Column<int>(n, [&](size_t i) { return p[i].pose; });
  d["n_samples"] = Column<long long>(n, [&](size_t i) { return p[i].n_samples; });
  d["t_start_s"] = Column<double>(n, [&](size_t i) { return p[i].t_start_s; });
  d["t_end_s"] = Column<double>(n, [&](size_t i) { return p[i].t_end_s; });
  d["temp_c"] = Column<double>(n, [&](size_t i) { return p[i].temp_c; });
  d["bad_rows"] = Column<long long>(n, [&](size_t i) { return p[i].bad_rows; });
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const std::string name = SensorName(s);
    d[(name + "_mean").c_str()] = Vectors(n, [&](size_t i) { return p[i].mean[si]; });
    d[(name + "_cov").c_str()] = Matrices(n, [&](size_t i) { return p[i].cov[si]; });
  }
  return d;
}

py::dict NoiseDict(const NoiseStats& noise) {
  py::dict d;
  d["t_start_s"] = noise.t_start_s;
  d["t_end_s"] = noise.t_end_s;
  for (Sensor s : kSensors) {
    const AllanCurve& c = noise.sensor[static_cast<int>(s)];
    py::dict a;
    a["tau_s"] = Array(c.tau_s);
    py::list adev;
    for (const auto& axis : c.adev) adev.append(Array(axis));
    a["adev"] = adev;  // per axis
    a["white_noise_density"] = py::cast(c.white_noise_density);
    a["bias_instability"] = py::cast(c.bias_instability);
    d[SensorName(s)] = a;
  }
  return d;
}

py::list MotionList(const std::vector<MotionSegment>& motion) {
  py::list out;
  for (const MotionSegment& m : motion) {
    py::dict d;
    d["from"] = m.from;
    d["to"] = m.to;
    d["t_s"] = Array(m.t_s);
    d["gyro"] = Vectors(m.t_s.size(), [&](size_t i) {
      return Eigen::Vector3d(m.gyro[0][i], m.gyro[1][i], m.gyro[2][i]);
    });
    out.append(d);
  }
  return out;
}

py::dict PlateauDict(const Plateau& p) {
  py::dict d;
  d["index"] = p.index;
  d["temp_c"] = p.temp_c;
  d["temp_min_c"] = p.temp_min_c;
  d["temp_max_c"] = p.temp_max_c;
  d["t_start_s"] = p.t_start_s;
  d["t_end_s"] = p.t_end_s;
  d["direction"] = PlateauDirectionName(p.direction);
  d["temp_known"] = p.temp_known;
  d["poses"] = PosesDict(p.poses);
  d["noise"] = p.noise ? py::object(NoiseDict(*p.noise)) : py::none();
  d["motion"] = MotionList(p.motion);
  return d;
}

py::dict PlanDict(const PosePlan& plan) {
  const auto& p = plan.poses;
  py::dict d;
  d["id"] = Column<int>(p.size(), [&](size_t i) { return p[i].id; });
  d["up"] = Vectors(p.size(), [&](size_t i) { return p[i].up; });
  d["rate_dps"] = Vectors(p.size(), [&](size_t i) { return p[i].rate_dps; });
  return d;
}

py::dict SummaryDict(const IngestSummary& s) {
  py::dict d;
  d["files"] = s.files;
  d["rows_read"] = s.rows_read;
  d["rows_used"] = s.rows_used;
  d["rejected"] = s.rejected;
  d["duration_s"] = s.duration_s;
  d["rate_hz"] = s.rate_hz;
  d["notes"] = s.notes;
  d["bad_rows"] = s.bad_rows;
  py::list listed;
  for (const BadRow& b : s.bad_rows_listed) {
    py::dict r;
    r["file"] = b.file;
    r["line"] = b.line;
    r["column"] = b.column;
    r["reason"] = b.reason;
    r["message"] = b.message;
    listed.append(r);
  }
  d["bad_rows_listed"] = listed;
  py::list excluded;
  for (const ExcludedPose& e : s.excluded_poses) {
    py::dict x;
    x["reason"] = PoseExclusionName(e.reason);
    x["plateau"] = e.plateau;
    x["pose"] = e.pose;
    x["n_samples"] = e.n_samples;
    x["t_start_s"] = e.t_start_s;
    x["t_end_s"] = e.t_end_s;
    x["best_match"] = e.best_match;
    py::list clipped;
    for (const ClippedAxis& c : e.clipped) clipped.append(py::make_tuple(c.axis, c.value));
    x["clipped"] = clipped;
    excluded.append(x);
  }
  d["excluded_poses"] = excluded;
  return d;
}

// ---------------------------------------------------------------- fit
py::dict ResidualsDict(const std::vector<PoseResidual>& r) {
  const size_t n = r.size();
  py::dict d;
  d["pose"] = Column<int>(n, [&](size_t i) { return r[i].pose; });
  d["train"] = Column<bool>(n, [&](size_t i) { return r[i].train; });
  d["outlier"] = Column<bool>(n, [&](size_t i) { return r[i].outlier; });
  py::list kind, unit;
  for (const PoseResidual& x : r) {
    kind.append(x.kind);
    unit.append(x.unit);
  }
  d["kind"] = kind;
  d["unit"] = unit;
  d["residual_si"] = Vectors(n, [&](size_t i) { return r[i].residual_si; });
  d["raw_residual_si"] = Vectors(n, [&](size_t i) { return r[i].raw_residual_si; });
  d["residual"] = Vectors(n, [&](size_t i) { return r[i].residual; });
  d["raw_residual"] = Vectors(n, [&](size_t i) { return r[i].raw_residual; });
  d["rho"] = Column<double>(n, [&](size_t i) { return r[i].rho; });
  d["weight"] = Column<double>(n, [&](size_t i) { return r[i].weight; });
  return d;
}

py::dict SensorFitDict(const SensorFit& f) {
  py::dict d;
  d["status"] = f.status;
  d["converged"] = f.converged;
  d["iterations"] = f.iterations;
  d["cost"] = f.cost;
  d["params"] = ParamDict(f.params);
  d["covariance"] = py::cast(Eigen::MatrixXd(f.covariance));
  d["crb"] = py::cast(Eigen::MatrixXd(f.crb));
  d["correlation"] = py::cast(Eigen::MatrixXd(f.correlation));
  d["std_over_crb"] = ParamDict(f.std_over_crb);
  d["residuals"] = ResidualsDict(f.residuals);
  d["gauge"] = f.gauge;
  d["fixed_params"] = f.fixed_params;
  d["crb_noise"] = f.crb_noise;
  d["residual_unit"] = f.residual_unit;
  for (const auto& [k, v] : {std::pair{"rms_train_si", f.rms_train_si},
                             {"rms_test_si", f.rms_test_si},
                             {"rms_raw_train_si", f.rms_raw_train_si},
                             {"rms_raw_test_si", f.rms_raw_test_si},
                             {"rms_train", f.rms_train},
                             {"rms_test", f.rms_test},
                             {"rms_raw_train", f.rms_raw_train},
                             {"rms_raw_test", f.rms_raw_test}}) {
    d[k] = v;
  }
  // Negative: not computed (SensorFit); None here.
  for (const auto& [k, v] : {std::pair{"rms_cv_si", f.rms_cv_si},
                             {"rms_cv_expected_si", f.rms_cv_expected_si},
                             {"rms_cv", f.rms_cv},
                             {"rms_cv_expected", f.rms_cv_expected},
                             {"p_value", f.p_value}}) {
    d[k] = v < 0 ? py::object(py::none()) : py::object(py::float_(v));
  }
  d["dof"] = f.dof;
  d["chi2"] = f.chi2;
  d["robust_loss"] = f.robust_loss;
  d["robust_scale_sigma"] = f.robust_scale_sigma;
  d["robust_iterations"] = f.robust_iterations;
  d["outliers"] = f.outliers;
  d["residual_scale"] = f.residual_scale;
  const auto& w = f.worst_poses;
  py::dict worst;
  worst["pose"] = Column<int>(w.size(), [&](size_t i) { return w[i].pose; });
  worst["train"] = Column<bool>(w.size(), [&](size_t i) { return w[i].train; });
  worst["t2"] = Column<double>(w.size(), [&](size_t i) { return w[i].t2; });
  worst["p_value"] = Column<double>(w.size(), [&](size_t i) { return w[i].p_value; });
  d["worst_poses"] = worst;
  d["reason"] = f.reason;  // why the sensor is not_determined, else empty
  const LeverArmFit& l = f.lever_arm;
  py::dict lever;
  lever["use"] = LeverArmUseName(l.use);
  lever["spinning_poses"] = l.spinning_poses;
  lever["r_m"] = py::cast(Eigen::VectorXd(l.r_m));
  lever["covariance"] = py::cast(Eigen::MatrixXd(l.covariance));
  d["lever_arm"] = lever;
  // K_g (output units per m/s^2, row = gyro axis) and the covariance of its
  // row-major entries, when estimated; else None.
  if (f.g_sensitivity.use == GSensitivityUse::kEstimated) {
    py::dict g;
    g["k_g"] = py::cast(Eigen::MatrixXd(f.g_sensitivity.k_g));
    g["covariance"] = py::cast(Eigen::MatrixXd(f.g_sensitivity.covariance));
    d["g_sensitivity"] = g;
  } else {
    d["g_sensitivity"] = py::none();
  }
  if (f.nonlinearity) {
    py::dict n;
    n["p_threshold"] = f.nonlinearity->p_threshold;
    const auto& a = f.nonlinearity->axis;
    n["pct"] = Column<double>(3, [&](size_t i) { return a[i].pct; });
    n["pct_std"] = Column<double>(3, [&](size_t i) { return a[i].pct_std; });
    n["z"] = Column<double>(3, [&](size_t i) { return a[i].z; });
    n["significant"] = Column<bool>(3, [&](size_t i) { return a[i].significant; });
    d["nonlinearity"] = n;
  } else {
    d["nonlinearity"] = py::none();
  }
  return d;
}

// ---------------------------------------------------------------- model
py::dict PolynomialDict(const ParamPolynomial& p) {
  py::dict d;
  d["order"] = p.order;
  d["coeffs"] = Array(p.coeffs);
  d["covariance"] = py::cast(p.covariance);
  d["loo_rms"] = p.loo_rms;
  d["chi2"] = p.chi2;
  d["dof"] = p.dof;
  return d;
}

py::object HysteresisDict(const std::optional<HysteresisReport>& h) {
  if (!h) return py::none();
  py::dict d;
  d["heating_plateaus"] = h->heating_plateaus;
  d["cooling_plateaus"] = h->cooling_plateaus;
  d["overlap_min_c"] = h->overlap_min_c;
  d["overlap_max_c"] = h->overlap_max_c;
  d["z_threshold"] = h->z_threshold;
  d["significant_params"] = h->significant_params;
  for (Sensor s : kSensors) {
    py::dict per_param;
    for (int i = 0; i < kNumParams; ++i) {
      const ParamHysteresis& ph = h->params[static_cast<int>(s)][i];
      const auto& pt = ph.points;
      py::dict x;
      x["temp_c"] = Column<double>(pt.size(), [&](size_t k) { return pt[k].temp_c; });
      x["difference"] = Column<double>(pt.size(), [&](size_t k) { return pt[k].difference; });
      x["std_dev"] = Column<double>(pt.size(), [&](size_t k) { return pt[k].std_dev; });
      x["z"] = Column<double>(pt.size(), [&](size_t k) { return pt[k].z; });
      x["max_abs_z"] = ph.max_abs_z;
      x["significant"] = ph.significant;
      per_param[ParamNames()[i]] = x;
    }
    d[SensorName(s)] = per_param;
  }
  return d;
}

py::object JointDict(const std::optional<JointReport>& j) {
  if (!j) return py::none();
  py::dict d;
  d["mode"] = JointModeName(j->mode);
  d["gauge_fixed"] = j->gauge_fixed;
  d["plateaus"] = j->plateaus;
  d["poses"] = j->poses;
  for (Sensor s : kSensors) {
    const JointSensorReport& r = j->sensor[static_cast<int>(s)];
    py::dict x;
    x["status"] = r.status;
    x["converged"] = r.converged;
    x["iterations"] = r.iterations;
    x["initial_chi2"] = r.initial_chi2;
    x["chi2"] = r.chi2;
    x["residuals"] = r.residuals;
    x["coefficients"] = r.coefficients;
    x["nuisance"] = r.nuisance;
    x["dof"] = r.dof;
    x["covariance_scale"] = r.covariance_scale;
    x["selection"] = JointOrderRuleName(r.selection);
    d[SensorName(s)] = x;
  }
  return d;
}

}  // namespace

py::dict PlateausDict(const PlateausArtifact& a) {
  py::dict d;
  d["unit_id"] = a.unit_id;
  d["sensor_profile"] = a.sensor_profile;
  d["metadata"] = a.metadata;
  d["units"] = Units(a.units);
  d["gravity_mps2"] = a.gravity_mps2;
  d["plan"] = PlanDict(a.plan);
  py::list plateaus;
  for (const Plateau& p : a.plateaus) plateaus.append(PlateauDict(p));
  d["plateaus"] = plateaus;
  py::dict trace;
  trace["t_s"] = Array(a.trace_t_s);
  trace["temp_c"] = Array(a.trace_temp_c);
  trace["chamber_c"] = Array(a.trace_chamber_c);  // empty without a chamber_c column
  d["trace"] = trace;
  d["summary"] = SummaryDict(a.summary);
  d["device_ids"] = py::make_tuple(a.device_ids[0], a.device_ids[1]);  // 0: unknown
  return d;
}

py::dict FitDict(const FitArtifact& a) {
  py::dict d;
  d["unit_id"] = a.unit_id;
  d["mode"] = a.mode;
  d["units"] = Units(a.units);
  d["gravity_mps2"] = a.gravity_mps2;
  py::list plateaus;
  for (const PlateauFit& p : a.plateaus) {
    py::dict x;
    x["plateau"] = p.plateau;
    x["temp_c"] = p.temp_c;
    x["direction"] = PlateauDirectionName(p.direction);
    for (Sensor s : kSensors) x[SensorName(s)] = SensorFitDict(p.sensor[static_cast<int>(s)]);
    plateaus.append(x);
  }
  d["plateaus"] = plateaus;
  return d;
}

py::dict ModelDict(const ThermalModel& m) {
  py::dict d;
  d["unit_id"] = m.unit_id;
  d["units"] = Units(m.units);
  d["t_ref_c"] = m.t_ref_c;
  d["t_min_c"] = m.t_min_c;
  d["t_max_c"] = m.t_max_c;
  d["criterion"] = m.criterion;
  d["method"] = ModelMethodName(m.method);
  d["branch"] = ModelBranchName(m.branch);
  py::dict params, coeff_cov;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    py::dict per_param;
    for (int i = 0; i < kNumParams; ++i)
      per_param[ParamNames()[i]] = PolynomialDict(m.params[si][i]);
    params[SensorName(s)] = per_param;
    // Empty (None) when the model has only the per-parameter blocks.
    coeff_cov[SensorName(s)] = m.coeff_covariance[si].size() == 0
                                   ? py::object(py::none())
                                   : py::object(py::cast(m.coeff_covariance[si]));
  }
  d["params"] = params;
  d["coeff_covariance"] = coeff_cov;
  d["hysteresis"] = HysteresisDict(m.hysteresis);
  d["joint"] = JointDict(m.joint);
  if (m.lever_arm) {
    py::dict l;
    l["r_m"] = py::cast(Eigen::VectorXd(m.lever_arm->r_m));
    l["covariance"] = py::cast(Eigen::MatrixXd(m.lever_arm->covariance));
    l["plateaus"] = m.lever_arm->plateaus;
    l["chi2"] = m.lever_arm->chi2;
    l["dof"] = m.lever_arm->dof;
    d["lever_arm"] = l;
  } else {
    d["lever_arm"] = py::none();
  }
  // Offsets-only models: {"accel": {"k_x": "nominal", ...}, ...}; None otherwise.
  if (m.scope) {
    py::dict scope;
    for (Sensor s : kSensors) {
      py::dict per_param;
      for (int i = 0; i < kNumParams; ++i)
        per_param[ParamNames()[i]] = ParamScopeName((*m.scope)[static_cast<int>(s)][i]);
      scope[SensorName(s)] = per_param;
    }
    d["scope"] = scope;
  } else {
    d["scope"] = py::none();
  }
  if (m.g_sensitivity) {
    py::dict g;
    for (int i = 0; i < kNumGSensitivity; ++i) {
      g[GSensitivityNames()[i]] = PolynomialDict((*m.g_sensitivity)[i]);
    }
    d["g_sensitivity"] = g;
  } else {
    d["g_sensitivity"] = py::none();
  }
  return d;
}

}  // namespace chambercal::python
