#include "thermal/thermal_fit.h"

#include "core/text_util.h"

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "core/error.h"
#include "core/statistics.h"
#include "thermal/g_sensitivity_model.h"
#include "thermal/order_selection.h"

namespace chambercal {
namespace {

const char* CriterionName(ThermalOptions::Criterion c) {
  switch (c) {
    case ThermalOptions::Criterion::kAic:
      return "aic";
    case ThermalOptions::Criterion::kAicc:
      return "aicc";
    case ThermalOptions::Criterion::kLeaveOneOut:
      return "leave_one_out";
  }
  return "aic";
}

// Largest |dt|, at least 1: the column scale that keeps the Vandermonde
// matrix well conditioned.
double Span(const std::vector<double>& dt) {
  double span = 1;
  for (double d : dt) span = std::max(span, std::abs(d));
  return span;
}

// Linear map G from the plateau values y to the coefficients of the weighted
// fit of the given order: c = G y, Cov(c) = G diag(sd^2) G^T.
Eigen::MatrixXd FitGain(const std::vector<double>& dt, const std::vector<double>& sd, int order) {
  const auto n = static_cast<Eigen::Index>(dt.size());
  const Eigen::Index k = order + 1;
  const double span = Span(dt);
  Eigen::MatrixXd a(n, k);
  Eigen::VectorXd w(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    w[i] = 1.0 / sd[static_cast<size_t>(i)];
    double p = 1;
    for (Eigen::Index j = 0; j < k; ++j, p *= dt[static_cast<size_t>(i)] / span) a(i, j) = w[i] * p;
  }
  const Eigen::MatrixXd cov_scaled =
      (a.transpose() * a).ldlt().solve(Eigen::MatrixXd::Identity(k, k));
  Eigen::MatrixXd g = cov_scaled * a.transpose() * w.asDiagonal();
  for (Eigen::Index j = 0; j < k; ++j) g.row(j) *= std::pow(span, -static_cast<double>(j));
  return g;
}

// One parameter over a set of plateaus.
struct Series {
  std::vector<double> dt, y, sd;
  bool held = false;  // zero variance everywhere: the fit held it fixed (a gauge)
};

Series MakeSeries(const std::vector<const PlateauFit*>& plateaus, int si, int param, double t_ref,
                  const std::string& sensor_param) {
  Series s;
  int zero = 0;
  for (const PlateauFit* p : plateaus) {
    const double var = p->sensor[si].covariance(param, param);
    s.dt.push_back(p->temp_c - t_ref);
    s.y.push_back(p->sensor[si].params[param]);
    s.sd.push_back(var > 0 ? std::sqrt(var) : 0.0);
    if (!(var > 0)) ++zero;
  }
  if (zero == static_cast<int>(plateaus.size())) {
    s.held = true;
  } else if (zero > 0) {
    throw Error(ErrorKind::kInput,
                sensor_param + " has zero variance at " + std::to_string(zero) + " of " +
                    std::to_string(plateaus.size()) + " plateaus",
                "regenerate fit.json; a parameter is either estimated or held at every plateau");
  }
  return s;
}

// Regression of all 24 parameters over `plateaus`. With `orders` null the
// order of each parameter is selected (up to max_order and the plateau
// count), otherwise min(orders[s][i], plateaus - 1) is used. Fills
// model->params and model->coeff_covariance.
void Regress(const ThermalOptions& options, const std::vector<const PlateauFit*>& plateaus,
             const std::array<std::array<int, kNumParams>, 2>* orders, bool with_loo,
             ThermalModel* model) {
  const int n = static_cast<int>(plateaus.size());
  const int max_order = std::max(0, std::min(options.max_order, n - 2));
  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    if (!model->Determined(sensor)) continue;  // no polynomials (ThermalModel::Determined)
    std::array<Eigen::MatrixXd, kNumParams> gain;
    std::array<double, kNumParams> inflation;
    for (int i = 0; i < kNumParams; ++i) {
      const std::string name = std::string(SensorName(sensor)) + "." + ParamNames()[i];
      const Series s = MakeSeries(plateaus, si, i, options.t_ref_c, name);
      ParamPolynomial poly;
      if (s.held) {
        // Held by the fit (reference-free gauge): a constant with no error.
        poly.order = 0;
        double mean = 0;
        for (double v : s.y) mean += v / n;
        poly.coeffs = {mean};
        poly.covariance = Eigen::MatrixXd::Zero(1, 1);
        poly.dof = n - 1;
        gain[i] = Eigen::MatrixXd::Constant(1, n, 1.0 / n);
        inflation[i] = 1;
      } else {
        const int order = orders ? std::max(0, std::min((*orders)[si][i], n - 1))
                          : options.fixed_order >= 0
                              ? std::min(options.fixed_order, n - 1)
                              : thermal_internal::SelectTwoStageOrder(options.criterion, s.dt, s.y,
                                                                      s.sd, max_order);
        poly = FitPolynomial(s.dt, s.y, s.sd, order, false);
        inflation[i] = options.inflate_by_chi2 && poly.dof > 0 && poly.chi2 > poly.dof
                           ? poly.chi2 / poly.dof
                           : 1.0;
        poly.covariance *= inflation[i];
        poly.loo_rms =
            with_loo && n >= order + 2 ? LeaveOneOutRms(s.dt, s.y, s.sd, order, nullptr) : 0;
        gain[i] = FitGain(s.dt, s.sd, order);
      }
      model->params[si][i] = std::move(poly);
    }
    // Joint covariance of all coefficients: Cov(c_i, c_j) =
    // G_i diag_p(Cov_p(i, j)) G_j^T, scaled by sqrt(f_i f_j) so that each
    // diagonal block equals the (inflated) per-parameter covariance.
    const int total = model->NumCoeffs(sensor);
    Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(total, total);
    for (int i = 0; i < kNumParams; ++i) {
      for (int j = 0; j <= i; ++j) {
        Eigen::VectorXd cij(n);
        for (int p = 0; p < n; ++p)
          cij[p] = plateaus[static_cast<size_t>(p)]->sensor[si].covariance(i, j);
        Eigen::MatrixXd block = gain[i] * cij.asDiagonal() * gain[j].transpose();
        block *= std::sqrt(inflation[i] * inflation[j]);
        const int ri = model->CoeffIndex(sensor, i, 0), rj = model->CoeffIndex(sensor, j, 0);
        cov.block(ri, rj, block.rows(), block.cols()) = block;
        cov.block(rj, ri, block.cols(), block.rows()) = block.transpose();
      }
    }
    model->coeff_covariance[si] = cov;
  }
}

// Sorted temperatures with neighbours closer than `merge_c` merged.
std::vector<double> MergeTemperatures(std::vector<double> t, double merge_c) {
  std::sort(t.begin(), t.end());
  std::vector<double> out;
  for (double v : t) {
    if (out.empty() || v - out.back() > merge_c) out.push_back(v);
  }
  return out;
}

// Lowest and highest plateau temperature [degC] of a branch.
void TempRange(const std::vector<const PlateauFit*>& v, double* lo, double* hi) {
  *lo = std::numeric_limits<double>::infinity();
  *hi = -*lo;
  for (const PlateauFit* p : v) {
    *lo = std::min(*lo, p->temp_c);
    *hi = std::max(*hi, p->temp_c);
  }
}

HysteresisReport Hysteresis(const ThermalOptions& options,
                            const std::vector<const PlateauFit*>& heating,
                            const std::vector<const PlateauFit*>& cooling,
                            const ThermalModel& pooled) {
  std::array<std::array<int, kNumParams>, 2> orders;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) orders[s][i] = pooled.params[s][i].order;
  }
  ThermalModel h = pooled, c = pooled;
  Regress(options, heating, &orders, false, &h);
  Regress(options, cooling, &orders, false, &c);

  HysteresisReport report;
  double h_lo, h_hi, c_lo, c_hi;
  TempRange(heating, &h_lo, &h_hi);
  TempRange(cooling, &c_lo, &c_hi);
  report.overlap_min_c = std::max(h_lo, c_lo);
  report.overlap_max_c = std::min(h_hi, c_hi);
  report.z_threshold = options.hysteresis_z_threshold;
  for (const PlateauFit* p : heating) report.heating_plateaus.push_back(p->plateau);
  for (const PlateauFit* p : cooling) report.cooling_plateaus.push_back(p->plateau);

  // The plateau temperatures of either branch inside the overlap (0.5 degC
  // apart at least: closer plateaus test the same thing).
  std::vector<double> temps;
  for (const auto* v : {&heating, &cooling}) {
    for (const PlateauFit* p : *v) {
      if (p->temp_c >= report.overlap_min_c - 1e-9 && p->temp_c <= report.overlap_max_c + 1e-9) {
        temps.push_back(p->temp_c);
      }
    }
  }
  temps = MergeTemperatures(temps, 0.5);
  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    if (!pooled.Determined(sensor)) continue;
    for (int i = 0; i < kNumParams; ++i) {
      ParamHysteresis& ph = report.params[si][i];
      for (double t : temps) {
        const double dt = t - options.t_ref_c;
        HysteresisPoint q;
        q.temp_c = t;
        q.difference = h.params[si][i].Evaluate(dt) - c.params[si][i].Evaluate(dt);
        q.std_dev = std::hypot(h.params[si][i].StdDev(dt), c.params[si][i].StdDev(dt));
        q.z = q.std_dev > 0 ? q.difference / q.std_dev : 0.0;
        ph.max_abs_z = std::max(ph.max_abs_z, std::abs(q.z));
        ph.points.push_back(q);
      }
      ph.significant = ph.max_abs_z > options.hysteresis_z_threshold;
      if (ph.significant) ++report.significant_params;
    }
  }
  return report;
}

}  // namespace

std::string ThermalSummary::BriefReport() const {
  std::ostringstream s;
  s << "thermal: " << plateaus_used << " plateaus used (" << ModelBranchName(branch) << ")";
  if (!plateaus_skipped.empty()) {
    s << ", skipped (fit not converged):";
    for (int p : plateaus_skipped) s << " " << p;
  }
  for (Sensor sensor : kSensors) {
    if (!not_determined_reason[static_cast<int>(sensor)].empty()) {
      s << "; " << SensorName(sensor) << " not determined";
      continue;
    }
    s << "; " << SensorName(sensor) << " orders";
    for (int i = 0; i < kNumParams; ++i) s << " " << order[static_cast<int>(sensor)][i];
  }
  if (lever_arm) {
    s << "; " << LeverArmText(lever_arm->r_m, lever_arm->covariance) << ", from "
      << lever_arm->plateaus << " plateaus";
    if (lever_arm->dof > 0) {
      char buf[80];
      std::snprintf(buf, sizeof(buf), " (scatter chi2 %.3g on %d dof)", lever_arm->chi2,
                    lever_arm->dof);
      s << buf;
    }
  }
  if (g_sensitivity_plateaus > 0) {
    s << "; gyro g-sensitivity from " << g_sensitivity_plateaus << " plateaus";
  }
  if (hysteresis_params >= 0) {
    s << "; hysteresis (" << heating_plateaus << " heating / " << cooling_plateaus
      << " cooling plateaus): " << hysteresis_params << " of 24 parameters significant";
  }
  for (const auto& w : warnings) s << "\n  warning: " << w;
  return s.str();
}

std::string ThermalSummary::FullReport() const {
  std::ostringstream s;
  s << BriefReport() << "\n  parameter        order  leave-one-plateau-out RMS (parameter units)";
  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    for (int i = 0; i < kNumParams; ++i) {
      char line[128];
      std::snprintf(line, sizeof(line), "\n  %-5s %-10s %5d  %.6g", SensorName(sensor),
                    ParamNames()[i], order[si][i], loo_rms[si][i]);
      s << line;
    }
  }
  return s.str();
}

std::optional<SweepLeverArm> CombineLeverArms(const std::vector<const PlateauFit*>& plateaus) {
  Eigen::Matrix3d info = Eigen::Matrix3d::Zero();
  Eigen::Vector3d weighted = Eigen::Vector3d::Zero();
  std::vector<const LeverArmFit*> fits;
  for (const PlateauFit* p : plateaus) {
    const LeverArmFit& l = p->sensor[static_cast<int>(Sensor::kAccel)].lever_arm;
    if (l.use != LeverArmUse::kEstimated) continue;
    const Eigen::Matrix3d w = l.covariance.inverse();
    info += w;
    weighted += w * l.r_m;
    fits.push_back(&l);
  }
  if (fits.empty()) return std::nullopt;
  SweepLeverArm out;
  out.covariance = info.inverse();
  out.r_m = out.covariance * weighted;
  out.plateaus = static_cast<int>(fits.size());
  for (const LeverArmFit* l : fits) {
    const Eigen::Vector3d d = l->r_m - out.r_m;
    out.chi2 += d.dot(l->covariance.ldlt().solve(d));
  }
  out.dof = 3 * (out.plateaus - 1);
  return out;
}

ParamPolynomial FitPolynomial(const std::vector<double>& dt, const std::vector<double>& y,
                              const std::vector<double>& sd, int order, bool inflate_by_chi2) {
  const auto n = static_cast<Eigen::Index>(dt.size());
  const Eigen::Index k = order + 1;
  // Column scaling by a temperature span keeps the Vandermonde matrix well
  // conditioned; coefficients are scaled back afterwards.
  const double span = Span(dt);
  Eigen::MatrixXd a(n, k);
  Eigen::VectorXd b(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double w = 1.0 / sd[static_cast<size_t>(i)];
    double p = 1;
    for (Eigen::Index j = 0; j < k; ++j, p *= dt[static_cast<size_t>(i)] / span) a(i, j) = w * p;
    b[i] = w * y[static_cast<size_t>(i)];
  }
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(a);
  const Eigen::VectorXd c_scaled = qr.solve(b);
  const Eigen::MatrixXd ata = a.transpose() * a;
  Eigen::MatrixXd cov_scaled = ata.ldlt().solve(Eigen::MatrixXd::Identity(k, k));
  ParamPolynomial poly;
  poly.order = order;
  poly.chi2 = (a * c_scaled - b).squaredNorm();
  poly.dof = static_cast<int>(n - k);
  if (inflate_by_chi2 && poly.dof > 0 && poly.chi2 > poly.dof) cov_scaled *= poly.chi2 / poly.dof;
  Eigen::VectorXd unscale(k);
  for (Eigen::Index j = 0; j < k; ++j) unscale[j] = std::pow(span, -static_cast<double>(j));
  const Eigen::VectorXd c = unscale.asDiagonal() * c_scaled;
  poly.coeffs.assign(c.data(), c.data() + k);
  poly.covariance = unscale.asDiagonal() * cov_scaled * unscale.asDiagonal();
  return poly;
}

double LeaveOneOutRms(const std::vector<double>& dt, const std::vector<double>& y,
                      const std::vector<double>& sd, int order, double* weighted) {
  const size_t n = dt.size();
  double sum = 0, wsum = 0;
  for (size_t leave = 0; leave < n; ++leave) {
    std::vector<double> t2, y2, s2;
    for (size_t i = 0; i < n; ++i) {
      if (i == leave) continue;
      t2.push_back(dt[i]);
      y2.push_back(y[i]);
      s2.push_back(sd[i]);
    }
    const ParamPolynomial p = FitPolynomial(t2, y2, s2, order, false);
    const double e = p.Evaluate(dt[leave]) - y[leave];
    sum += e * e;
    // Normalised by the total predictive variance of the left-out point.
    const double var = sd[leave] * sd[leave] + std::pow(p.StdDev(dt[leave]), 2);
    wsum += e * e / var;
  }
  if (weighted) *weighted = wsum;
  return n ? std::sqrt(sum / static_cast<double>(n)) : 0;
}

std::vector<std::optional<ModelBranch>> PlateauBranches(const FitArtifact& fit,
                                                        bool first_joins_next_branch) {
  const auto branch_of = [](PlateauDirection d) -> std::optional<ModelBranch> {
    if (d == PlateauDirection::kHeating) return ModelBranch::kHeating;
    if (d == PlateauDirection::kCooling) return ModelBranch::kCooling;
    return std::nullopt;
  };
  std::vector<std::optional<ModelBranch>> out;
  for (size_t i = 0; i < fit.plateaus.size(); ++i) {
    const PlateauDirection d = fit.plateaus[i].direction;
    std::optional<ModelBranch> b = branch_of(d);
    if (!b && d == PlateauDirection::kFirst && first_joins_next_branch &&
        i + 1 < fit.plateaus.size()) {
      b = branch_of(fit.plateaus[i + 1].direction);
    }
    out.push_back(b);
  }
  return out;
}

namespace {

void ValidateOptions(const ThermalOptions& options) {
  if (options.max_order < 0 || options.max_order > 6) {
    throw Error(ErrorKind::kUsage, "max_order must be within 0..6", "pass --max-order 0..6");
  }
  if (options.fixed_order < -1 || options.fixed_order > 6) {
    throw Error(ErrorKind::kUsage, "fixed_order must be -1 (select) or within 0..6",
                "pass --order 0..6");
  }
  if (!(options.hysteresis_z_threshold > 0)) {
    throw Error(ErrorKind::kUsage, "hysteresis_z_threshold must be > 0",
                "pass a positive --hysteresis-z");
  }
}

// The converged plateau fits, all and per branch.
struct BranchPlateaus {
  std::vector<const PlateauFit*> used, heating, cooling;
};

// Per sensor: why no plateau of `fit` determines it (its fit is
// not_determined at every plateau: the first plateau's reason), empty when
// one does. Throws kNumerical when neither sensor is determined anywhere.
std::array<std::string, 2> UndeterminedSensors(const FitArtifact& fit) {
  std::array<std::string, 2> reason;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const bool none =
        !fit.plateaus.empty() &&
        std::all_of(fit.plateaus.begin(), fit.plateaus.end(), [&](const PlateauFit& p) {
          return p.sensor[si].status == kStatusNotDetermined;
        });
    if (none) {
      reason[si] = "not determined at any plateau; plateau " +
                   std::to_string(fit.plateaus.front().plateau) + ": " +
                   fit.plateaus.front().sensor[si].reason;
    }
  }
  if (!reason[0].empty() && !reason[1].empty()) {
    throw Error(ErrorKind::kNumerical,
                "no sensor is determined by the plateaus' poses: accel " + reason[0],
                "see the fit summary: add poses that determine a sensor");
  }
  return reason;
}

// Sorts the plateaus into branches, skipping (or refusing) unconverged ones,
// and picks those of the written model (ThermalOptions::branch). A sensor
// not determined at any plateau (`undetermined`) does not count: the
// plateaus where the other sensor converged are used.
BranchPlateaus SortPlateaus(const ThermalOptions& options, const FitArtifact& fit,
                            const std::array<std::string, 2>& undetermined, ThermalSummary* sum) {
  const std::vector<std::optional<ModelBranch>> branches =
      PlateauBranches(fit, options.first_joins_next_branch);
  BranchPlateaus b;
  for (size_t k = 0; k < fit.plateaus.size(); ++k) {
    const PlateauFit& p = fit.plateaus[k];
    const bool ok = (!undetermined[0].empty() || p.sensor[0].converged) &&
                    (!undetermined[1].empty() || p.sensor[1].converged);
    if (!ok) {
      if (!options.skip_unconverged) {
        throw Error(ErrorKind::kNumerical,
                    "plateau " + std::to_string(p.plateau) + " did not converge in the fit",
                    "re-run fit, or allow skipping unconverged plateaus");
      }
      sum->plateaus_skipped.push_back(p.plateau);
      continue;
    }
    b.used.push_back(&p);
    if (branches[k] == ModelBranch::kHeating) b.heating.push_back(&p);
    if (branches[k] == ModelBranch::kCooling) b.cooling.push_back(&p);
  }
  sum->heating_plateaus = static_cast<int>(b.heating.size());
  sum->cooling_plateaus = static_cast<int>(b.cooling.size());
  return b;
}

// The hysteresis report into `model` when both branches have 2 plateaus
// and overlap in temperature.
void AddHysteresis(const ThermalOptions& options, const BranchPlateaus& b, ThermalModel* model,
                   ThermalSummary* sum) {
  if (!options.hysteresis || b.heating.size() < 2 || b.cooling.size() < 2) return;
  double h_lo, h_hi, c_lo, c_hi;
  TempRange(b.heating, &h_lo, &h_hi);
  TempRange(b.cooling, &c_lo, &c_hi);
  if (std::min(h_hi, c_hi) >= std::max(h_lo, c_lo)) {
    model->hysteresis = Hysteresis(options, b.heating, b.cooling, *model);
    sum->hysteresis_params = model->hysteresis->significant_params;
  } else {
    sum->warnings.push_back(
        "heating and cooling branches do not overlap in temperature; no "
        "hysteresis report");
  }
}

}  // namespace

ThermalModel FitThermalModel(const ThermalOptions& options, const FitArtifact& fit,
                             ThermalSummary* summary) {
  ThermalSummary local;
  ThermalSummary& sum = summary ? *summary : local;
  sum = ThermalSummary{};
  ValidateOptions(options);
  const std::array<std::string, 2> undetermined = UndeterminedSensors(fit);
  sum.not_determined_reason = undetermined;
  for (Sensor s : kSensors) {
    if (undetermined[static_cast<int>(s)].empty()) continue;
    sum.warnings.push_back(std::string(SensorName(s)) + " " + undetermined[static_cast<int>(s)] +
                           "; model.json marks it not_determined");
  }
  const BranchPlateaus b = SortPlateaus(options, fit, undetermined, &sum);
  const std::vector<const PlateauFit*>* model_plateaus = &b.used;
  if (options.branch == ThermalOptions::Branch::kHeating) model_plateaus = &b.heating;
  if (options.branch == ThermalOptions::Branch::kCooling) model_plateaus = &b.cooling;
  sum.branch = options.branch;
  if (model_plateaus->empty()) {
    if (b.used.empty()) {
      throw Error(ErrorKind::kInput, "no converged plateau fits to regress on temperature",
                  "check the fit stage's summary");
    }
    throw Error(
        ErrorKind::kInput,
        std::string("the sweep has no converged ") + ModelBranchName(sum.branch) + " plateaus",
        "write the pooled model or the other branch");
  }
  sum.plateaus_used = static_cast<int>(model_plateaus->size());
  for (const PlateauFit* p : *model_plateaus) sum.model_plateaus.push_back(p->plateau);

  ThermalModel model;
  model.unit_id = fit.unit_id;
  model.units = fit.units;
  model.t_ref_c = options.t_ref_c;
  TempRange(*model_plateaus, &model.t_min_c, &model.t_max_c);
  model.criterion = CriterionName(options.criterion);
  model.method = ModelMethod::kTwoStage;
  model.branch = sum.branch;
  model.not_determined_reason = undetermined;
  const double span = model.t_max_c - model.t_min_c;
  ThermalOptions regress_options = options;
  if (model_plateaus->size() < 2 || span < options.min_span_c) {
    const std::string what = std::to_string(model_plateaus->size()) + " usable plateau" +
                             (model_plateaus->size() == 1 ? "" : "s") + " spanning " +
                             FormatDouble(span) +
                             " degC (a temperature model needs at least 2 plateaus " +
                             FormatDouble(options.min_span_c) + " degC apart)";
    if (!options.allow_constant) {
      throw Error(ErrorKind::kInput, "the sweep has " + what,
                  "add plateaus at other temperatures, or pass --constant to write a "
                  "constant (temperature-independent) model labelled as such");
    }
    sum.warnings.push_back("constant model: the sweep has " + what);
    regress_options.fixed_order = 0;
    regress_options.orders.reset();
    model.method = ModelMethod::kConstant;
  }
  Regress(regress_options, *model_plateaus,
          regress_options.orders ? &*regress_options.orders : nullptr, true, &model);
  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    for (int i = 0; i < kNumParams; ++i) {
      sum.order[si][i] = model.params[si][i].order;
      sum.loo_rms[si][i] = model.params[si][i].loo_rms;
    }
  }
  AddHysteresis(options, b, &model, &sum);
  model.lever_arm = CombineLeverArms(*model_plateaus);
  sum.lever_arm = model.lever_arm;
  if (const auto g = RegressGSensitivity(regress_options, *model_plateaus)) {
    model.g_sensitivity = g->polys;
    sum.g_sensitivity_plateaus = g->plateaus;
    if (g->plateaus < sum.plateaus_used) {
      sum.warnings.push_back(
          "the gyroscope g-sensitivity is regressed on the " + std::to_string(g->plateaus) +
          " of " + std::to_string(sum.plateaus_used) + " plateaus whose fits estimated it");
    }
  }
  if (model.lever_arm && model.lever_arm->dof > 0 &&
      ChiSquareUpperTail(model.lever_arm->chi2, model.lever_arm->dof) < 1e-6) {
    sum.warnings.push_back("the plateaus' lever-arm estimates disagree (chi2 " +
                           FormatDouble(model.lever_arm->chi2) + " on " +
                           std::to_string(model.lever_arm->dof) +
                           " dof, p < 1e-6): the sensor moved on the table between plateaus, or "
                           "the accelerometer model does not fit the spinning poses");
  }
  return model;
}

}  // namespace chambercal
