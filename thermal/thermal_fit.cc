#include "thermal/thermal_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "core/error.h"

namespace chambercal {

std::string ThermalSummary::BriefReport() const {
  std::ostringstream s;
  s << "thermal: " << plateaus_used << " plateaus used";
  if (!plateaus_skipped.empty()) {
    s << ", skipped (fit not converged):";
    for (int p : plateaus_skipped) s << " " << p;
  }
  for (Sensor sensor : kSensors) {
    s << "; " << SensorName(sensor) << " orders";
    for (int i = 0; i < kNumParams; ++i) s << " " << order[static_cast<int>(sensor)][i];
  }
  return s.str();
}

ParamPolynomial FitPolynomial(const std::vector<double>& dt, const std::vector<double>& y,
                              const std::vector<double>& sd, int order, bool inflate_by_chi2) {
  const auto n = static_cast<Eigen::Index>(dt.size());
  const Eigen::Index k = order + 1;
  // Column scaling by a temperature span keeps the Vandermonde matrix well
  // conditioned; coefficients are scaled back afterwards.
  double span = 1;
  for (double d : dt) span = std::max(span, std::abs(d));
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

ThermalModel FitThermalModel(const ThermalOptions& options, const FitArtifact& fit,
                             ThermalSummary* summary) {
  ThermalSummary local;
  ThermalSummary& sum = summary ? *summary : local;
  sum = ThermalSummary{};
  if (options.max_order < 0 || options.max_order > 6) {
    throw Error(ErrorKind::kUsage, "max_order must be within 0..6", "pass --max-order 0..6");
  }
  std::vector<const PlateauFit*> used;
  for (const PlateauFit& p : fit.plateaus) {
    const bool ok = p.sensor[0].converged && p.sensor[1].converged;
    if (!ok) {
      if (!options.skip_unconverged) {
        throw Error(ErrorKind::kNumerical,
                    "plateau " + std::to_string(p.plateau) + " did not converge in the fit",
                    "re-run fit, or allow skipping unconverged plateaus");
      }
      sum.plateaus_skipped.push_back(p.plateau);
      continue;
    }
    used.push_back(&p);
  }
  if (used.empty()) {
    throw Error(ErrorKind::kInput, "no converged plateau fits to regress on temperature",
                "check the fit stage's summary");
  }
  sum.plateaus_used = static_cast<int>(used.size());

  ThermalModel model;
  model.unit_id = fit.unit_id;
  model.units = fit.units;
  model.t_ref_c = options.t_ref_c;
  model.t_min_c = std::numeric_limits<double>::infinity();
  model.t_max_c = -std::numeric_limits<double>::infinity();
  std::vector<double> dt;
  for (const PlateauFit* p : used) {
    dt.push_back(p->temp_c - options.t_ref_c);
    model.t_min_c = std::min(model.t_min_c, p->temp_c);
    model.t_max_c = std::max(model.t_max_c, p->temp_c);
  }
  model.criterion = options.criterion == ThermalOptions::Criterion::kAicc ? "aicc" : "leave_one_out";
  const int n = static_cast<int>(used.size());
  const int max_order = std::max(0, std::min(options.max_order, n - 2));

  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    for (int i = 0; i < kNumParams; ++i) {
      std::vector<double> y, sd;
      for (const PlateauFit* p : used) {
        y.push_back(p->sensor[si].params[i]);
        sd.push_back(std::sqrt(std::max(p->sensor[si].covariance(i, i), 1e-300)));
      }
      int best = 0;
      double best_score = std::numeric_limits<double>::infinity();
      for (int order = 0; order <= max_order; ++order) {
        double score;
        if (options.criterion == ThermalOptions::Criterion::kAicc) {
          const ParamPolynomial p = FitPolynomial(dt, y, sd, order, false);
          const double k = order + 1;
          score = p.chi2 + 2 * k + (n - k - 1 > 0 ? 2 * k * (k + 1) / (n - k - 1) : 1e300);
        } else {
          LeaveOneOutRms(dt, y, sd, order, &score);
        }
        if (score < best_score) {
          best_score = score;
          best = order;
        }
      }
      ParamPolynomial poly = FitPolynomial(dt, y, sd, best, options.inflate_by_chi2);
      poly.loo_rms = n >= best + 2 ? LeaveOneOutRms(dt, y, sd, best, nullptr) : 0;
      model.params[si][i] = std::move(poly);
      sum.order[si][i] = best;
    }
  }
  return model;
}

}  // namespace chambercal
