#include "thermal/order_selection.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

namespace chambercal::thermal_internal {

int SelectTwoStageOrder(ThermalOptions::Criterion criterion, const std::vector<double>& dt,
                        const std::vector<double>& y, const std::vector<double>& sd,
                        int max_order) {
  const int n = static_cast<int>(dt.size());
  int best = 0;
  double best_score = std::numeric_limits<double>::infinity();
  for (int order = 0; order <= max_order; ++order) {
    double score;
    if (criterion == ThermalOptions::Criterion::kAic) {
      const ParamPolynomial p = FitPolynomial(dt, y, sd, order, false);
      score = p.chi2 + 2.0 * (order + 1);
    } else if (criterion == ThermalOptions::Criterion::kAicc) {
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
  return best;
}

namespace {

using Counts = std::array<int, kNumParams>;

// Jacobi scaling: the criterion does not depend on the units.
Eigen::VectorXd JacobiScale(const Eigen::MatrixXd& h) {
  const Eigen::Index m = h.rows();
  Eigen::VectorXd d(m);
  for (Eigen::Index i = 0; i < m; ++i) d[i] = 1.0 / std::sqrt(std::max(h(i, i), 1e-300));
  return d;
}

// The sub-models of the largest model on its linearisation; the columns
// from always_from on (-1: none) are in every one.
class SubsetModels {
 public:
  SubsetModels(const Eigen::MatrixXd& h, const Eigen::VectorXd& c, const Counts& col, double price,
               int always_from)
      : col_(col),
        price_(price),
        m_(h.rows()),
        always_(always_from < 0 ? m_ : always_from),
        d_(JacobiScale(h)),
        hs_(d_.asDiagonal() * h * d_.asDiagonal()),
        g_(hs_ * c.cwiseQuotient(d_)) {}

  // AIC(S) - chi2(full) - c^T h c of the model with `counts` coefficients per
  // parameter; +inf when h_SS is not positive definite. Optionally the
  // linear solution and its covariance in the full layout.
  double Evaluate(const Counts& counts, Eigen::VectorXd* solution,
                  Eigen::MatrixXd* covariance) const {
    std::vector<Eigen::Index> idx;
    for (int j = 0; j < kNumParams; ++j) {
      for (int k = 0; k < counts[j] && col_[j] >= 0; ++k) idx.push_back(col_[j] + k);
    }
    for (Eigen::Index a = always_; a < m_; ++a) idx.push_back(a);
    const Eigen::Index ns = static_cast<Eigen::Index>(idx.size());
    Eigen::MatrixXd hss(ns, ns);
    Eigen::VectorXd gs(ns);
    for (Eigen::Index a = 0; a < ns; ++a) {
      gs[a] = g_[idx[static_cast<size_t>(a)]];
      for (Eigen::Index b = 0; b < ns; ++b) {
        hss(a, b) = hs_(idx[static_cast<size_t>(a)], idx[static_cast<size_t>(b)]);
      }
    }
    Eigen::LLT<Eigen::MatrixXd> llt(hss);
    if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const Eigen::VectorXd sol = llt.solve(gs);
    if (solution) {
      solution->setZero(m_);
      for (Eigen::Index a = 0; a < ns; ++a) {
        (*solution)[idx[static_cast<size_t>(a)]] = sol[a] * d_[idx[static_cast<size_t>(a)]];
      }
    }
    if (covariance) {
      const Eigen::MatrixXd inv = llt.solve(Eigen::MatrixXd::Identity(ns, ns));
      covariance->setZero(m_, m_);
      for (Eigen::Index a = 0; a < ns; ++a) {
        for (Eigen::Index b = 0; b < ns; ++b) {
          const Eigen::Index ia = idx[static_cast<size_t>(a)], ib = idx[static_cast<size_t>(b)];
          (*covariance)(ia, ib) = inv(a, b) * d_[ia] * d_[ib];
        }
      }
    }
    return -gs.dot(sol) + price_ * static_cast<double>(ns);
  }

  // Free coefficients of a model.
  double Size(const Counts& counts) const {
    double total = static_cast<double>(m_ - always_);
    for (int j = 0; j < kNumParams; ++j) total += col_[j] >= 0 ? counts[j] : 0;
    return total;
  }

  Eigen::Index Rows() const { return m_; }

 private:
  Counts col_;
  double price_;
  Eigen::Index m_, always_;
  Eigen::VectorXd d_;
  Eigen::MatrixXd hs_;
  Eigen::VectorXd g_;
};

// Calls `visit` with every model that differs from `n` in the count
// (1..full_n[j]) of one free parameter, then, with radius >= 2, of two.
void ForEachNeighbour(const Counts& col, const Counts& full_n, const Counts& n, int radius,
                      const std::function<void(const Counts&)>& visit) {
  for (int j = 0; j < kNumParams; ++j) {
    if (col[j] < 0) continue;
    for (int k = 1; k <= full_n[j]; ++k) {
      if (k == n[j]) continue;
      Counts trial = n;
      trial[j] = k;
      visit(trial);
    }
  }
  if (radius < 2) return;
  for (int j = 0; j < kNumParams; ++j) {
    if (col[j] < 0) continue;
    for (int j2 = j + 1; j2 < kNumParams; ++j2) {
      if (col[j2] < 0) continue;
      for (int k = 1; k <= full_n[j]; ++k) {
        if (k == n[j]) continue;
        for (int k2 = 1; k2 <= full_n[j2]; ++k2) {
          if (k2 == n[j2]) continue;
          Counts trial = n;
          trial[j] = k;
          trial[j2] = k2;
          visit(trial);
        }
      }
    }
  }
}

// The Akaike-weighted average over the selected model (out->n, criterion
// `best`) and its neighbours within `radius`: replaces out's estimate,
// covariance and effective size. Every neighbour's criterion is >= best (the
// search stopped), so every weight is <= 1.
void AverageNeighbours(const SubsetModels& models, const Counts& col, const Counts& full_n,
                       int radius, double best, JointSelection* out) {
  std::vector<Eigen::VectorXd> sols;
  std::vector<Eigen::MatrixXd> covs;
  std::vector<double> weights, sizes;
  sols.push_back(out->c);
  covs.push_back(out->cov);
  weights.push_back(1.0);
  sizes.push_back(models.Size(out->n));
  ForEachNeighbour(col, full_n, out->n, radius, [&](const Counts& trial) {
    Eigen::VectorXd sol;
    Eigen::MatrixXd cov;
    const double v = models.Evaluate(trial, &sol, &cov);
    if (!std::isfinite(v)) return;
    weights.push_back(std::exp(-0.5 * (v - best)));
    sizes.push_back(models.Size(trial));
    sols.push_back(sol);
    covs.push_back(cov);
  });
  const Eigen::Index m = models.Rows();
  double total = 0;
  for (double w : weights) total += w;
  Eigen::VectorXd avg = Eigen::VectorXd::Zero(m);
  out->effective = 0;
  for (size_t i = 0; i < sols.size(); ++i) {
    avg += weights[i] / total * sols[i];
    out->effective += weights[i] / total * sizes[i];
  }
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(m, m);
  for (size_t i = 0; i < sols.size(); ++i) {
    const Eigen::VectorXd dev = sols[i] - avg;
    cov += weights[i] / total * (covs[i] + dev * dev.transpose());
  }
  out->c = avg;
  out->cov = 0.5 * (cov + cov.transpose());
  out->models = static_cast<int>(sols.size());
  out->selected_weight = weights[0] / total;
}

}  // namespace

JointSelection SelectJointOrders(const Eigen::MatrixXd& h, const Eigen::VectorXd& c,
                                 const std::array<int, kNumParams>& col,
                                 const std::array<int, kNumParams>& full_n,
                                 std::array<int, kNumParams> n, double price, bool average,
                                 int radius, int always_from) {
  const SubsetModels models(h, c, col, price, always_from);
  for (int j = 0; j < kNumParams; ++j) {
    if (col[j] >= 0) n[j] = std::clamp(n[j], 1, full_n[j]);
  }
  JointSelection out;
  const double start = models.Evaluate(n, nullptr, nullptr);
  double best = start;
  for (;;) {
    // Round-off margin: a move must lower the criterion by more than this.
    const double margin = 1e-9 * (1 + std::abs(best));
    double step_best = best;
    Counts step = n;
    bool moved = false;
    ForEachNeighbour(col, full_n, n, 1, [&](const Counts& trial) {
      const double v = models.Evaluate(trial, nullptr, nullptr);
      if (v < step_best - margin) {
        step_best = v;
        step = trial;
        moved = true;
      }
    });
    if (!moved) break;
    n = step;
    best = step_best;
    ++out.steps;
  }
  out.n = n;
  models.Evaluate(n, &out.c, &out.cov);
  out.effective = models.Size(n);
  if (average) AverageNeighbours(models, col, full_n, radius, best, &out);
  return out;
}

}  // namespace chambercal::thermal_internal
