#include "thermal/shrinkage.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace chambercal {
namespace {

// inv(a) as scale * inv(scale * a * scale) * scale (the Cholesky factorisation
// on the diagonally scaled matrix); throws kNumerical with `message` when that
// matrix is not positive definite.
Eigen::MatrixXd ScaledSpdInverse(const Eigen::MatrixXd& a, const Eigen::VectorXd& scale,
                                 const char* message) {
  Eigen::LLT<Eigen::MatrixXd> llt(scale.asDiagonal() * a * scale.asDiagonal());
  if (llt.info() != Eigen::Success) {
    throw Error(ErrorKind::kNumerical, message, "add plateaus or poses, or lower max_order");
  }
  return scale.asDiagonal() *
         Eigen::MatrixXd(llt.solve(Eigen::MatrixXd::Identity(a.rows(), a.cols()))) *
         scale.asDiagonal();
}

// The penalised coefficients (group >= 0): their estimates c_G, their block
// V_GG of the estimate's covariance, the group of each and the coefficients
// per group.
struct PenalisedBlock {
  Eigen::MatrixXd vgg;
  Eigen::VectorXd cg;
  std::vector<int> g_of, count;
};

// Also sets error_variance[g] to the mean V_ii over group g.
PenalisedBlock Penalised(const Eigen::MatrixXd& v, const Eigen::VectorXd& estimate,
                         const std::vector<int>& group, int num_groups,
                         std::vector<double>* error_variance) {
  const Eigen::Index m = v.rows();
  std::vector<Eigen::Index> pen;
  for (Eigen::Index i = 0; i < m; ++i) {
    if (group[static_cast<size_t>(i)] >= 0) pen.push_back(i);
  }
  const Eigen::Index np = static_cast<Eigen::Index>(pen.size());
  PenalisedBlock p;
  p.vgg.resize(np, np);
  p.cg.resize(np);
  p.g_of.assign(static_cast<size_t>(np), 0);
  p.count.assign(static_cast<size_t>(num_groups), 0);
  for (Eigen::Index a = 0; a < np; ++a) {
    const Eigen::Index ia = pen[static_cast<size_t>(a)];
    p.cg[a] = estimate[ia];
    for (Eigen::Index b = 0; b < np; ++b) p.vgg(a, b) = v(ia, pen[static_cast<size_t>(b)]);
    const int g = group[static_cast<size_t>(ia)];
    p.g_of[static_cast<size_t>(a)] = g;
    (*error_variance)[static_cast<size_t>(g)] += p.vgg(a, a);
    ++p.count[static_cast<size_t>(g)];
  }
  for (int g = 0; g < num_groups; ++g) {
    if (p.count[static_cast<size_t>(g)]) {
      (*error_variance)[static_cast<size_t>(g)] /= p.count[static_cast<size_t>(g)];
    }
  }
  return p;
}

// -2 log marginal likelihood of the penalised estimates (+ constant):
// log det(S) + c_G^T inv(S) c_G, S = V_GG + diag(tau^2).
double MarginalNll(const PenalisedBlock& p, const std::vector<double>& tau2) {
  const Eigen::Index np = p.cg.size();
  Eigen::MatrixXd sm = p.vgg;
  for (Eigen::Index a = 0; a < np; ++a)
    sm(a, a) += tau2[static_cast<size_t>(p.g_of[static_cast<size_t>(a)])];
  const Eigen::VectorXd e = sm.diagonal().cwiseSqrt().cwiseInverse();
  Eigen::LLT<Eigen::MatrixXd> llt(e.asDiagonal() * sm * e.asDiagonal());
  if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
  const Eigen::VectorXd z = e.cwiseProduct(p.cg);
  double logdet = -2 * e.array().log().sum();
  for (Eigen::Index a = 0; a < np; ++a) logdet += 2 * std::log(llt.matrixL()(a, a));
  return logdet + z.dot(llt.solve(z));
}

// Group g's prior variance tau2[g] that minimises MarginalNll with the other
// groups' held, in x = log10(tau_g^2 / scale): 0 or a grid (10^-3 .. 10^10
// in steps of 0.25) for the bracket, then golden section to 0.002 decades.
void SearchGroup(const PenalisedBlock& p, int g, double scale, std::vector<double>* tau2) {
  double& t = (*tau2)[static_cast<size_t>(g)];
  auto at = [&](double x) {
    t = scale * std::pow(10.0, x);
    return MarginalNll(p, *tau2);
  };
  t = 0;
  double best = MarginalNll(p, *tau2), best_x = -std::numeric_limits<double>::infinity();
  constexpr double kLo = -3, kHi = 10, kStep = 0.25;
  for (double x = kLo; x <= kHi + 1e-9; x += kStep) {
    const double f = at(x);
    if (f < best) {
      best = f;
      best_x = x;
    }
  }
  if (!std::isfinite(best_x)) {
    t = 0;
    return;
  }
  double a = std::max(kLo, best_x - kStep), b = std::min(kHi, best_x + kStep);
  const double r = 0.5 * (std::sqrt(5.0) - 1);
  double x1 = b - r * (b - a), x2 = a + r * (b - a);
  double f1 = at(x1), f2 = at(x2);
  while (b - a > 0.002) {
    if (f1 < f2) {
      b = x2;
      x2 = x1;
      f2 = f1;
      x1 = b - r * (b - a);
      f1 = at(x1);
    } else {
      a = x1;
      x1 = x2;
      f1 = f2;
      x2 = a + r * (b - a);
      f2 = at(x2);
    }
  }
  const double xm = f1 < f2 ? x1 : x2;
  if (std::min(f1, f2) < best) best_x = xm;
  t = scale * std::pow(10.0, best_x);
}

// The type-II maximum-likelihood prior variances: coordinate search over the
// groups from tau_g^2 = error_variance_g, sweeps until none moves by more
// than 0.01 decades (at most 8).
void FitPriorVariances(const PenalisedBlock& p, const std::vector<double>& error_variance,
                       std::vector<double>* tau2) {
  const int num_groups = static_cast<int>(error_variance.size());
  for (int g = 0; g < num_groups; ++g)
    (*tau2)[static_cast<size_t>(g)] = error_variance[static_cast<size_t>(g)];
  for (int sweep = 0; sweep < 8; ++sweep) {
    bool moved = false;
    for (int g = 0; g < num_groups; ++g) {
      if (!p.count[static_cast<size_t>(g)]) continue;
      const double before = (*tau2)[static_cast<size_t>(g)];
      SearchGroup(p, g, error_variance[static_cast<size_t>(g)], tau2);
      const double t = (*tau2)[static_cast<size_t>(g)];
      const bool same = (before == 0 && t == 0) ||
                        (before > 0 && t > 0 && std::abs(std::log10(t / before)) < 0.01);
      moved = moved || !same;
    }
    if (!moved) break;
  }
}

// Posterior mean and covariance over the coefficients whose prior is not a
// point mass at 0, and the effective number of coefficients.
void Posterior(const Eigen::MatrixXd& h, const Eigen::VectorXd& estimate,
               const std::vector<int>& group, ShrinkageResult* out) {
  const std::vector<double>& tau2 = out->prior_variance;
  const Eigen::Index m = h.rows();
  std::vector<Eigen::Index> idx;
  for (Eigen::Index i = 0; i < m; ++i) {
    const int g = group[static_cast<size_t>(i)];
    if (g < 0 || tau2[static_cast<size_t>(g)] > 0) idx.push_back(i);
  }
  const Eigen::Index ns = static_cast<Eigen::Index>(idx.size());
  const Eigen::VectorXd hc = h * estimate;
  Eigen::MatrixXd hss(ns, ns);
  Eigen::VectorXd gs(ns);
  for (Eigen::Index a = 0; a < ns; ++a) {
    const Eigen::Index ia = idx[static_cast<size_t>(a)];
    gs[a] = hc[ia];
    for (Eigen::Index b = 0; b < ns; ++b) hss(a, b) = h(ia, idx[static_cast<size_t>(b)]);
  }
  Eigen::MatrixXd pss = hss;
  for (Eigen::Index a = 0; a < ns; ++a) {
    const int g = group[static_cast<size_t>(idx[static_cast<size_t>(a)])];
    if (g >= 0) pss(a, a) += 1.0 / tau2[static_cast<size_t>(g)];
  }
  const Eigen::VectorXd e = pss.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd inv =
      ScaledSpdInverse(pss, e, "empirical-Bayes shrinkage: singular posterior information");
  const Eigen::VectorXd sol = inv * gs;
  out->mean.setZero(m);
  out->covariance.setZero(m, m);
  for (Eigen::Index a = 0; a < ns; ++a) {
    out->mean[idx[static_cast<size_t>(a)]] = sol[a];
    for (Eigen::Index b = 0; b < ns; ++b) {
      out->covariance(idx[static_cast<size_t>(a)], idx[static_cast<size_t>(b)]) = inv(a, b);
    }
  }
  out->covariance = 0.5 * (out->covariance + out->covariance.transpose());
  out->effective_coefficients = (inv * hss).trace();
}

}  // namespace

ShrinkageResult EmpiricalBayesShrinkage(const Eigen::MatrixXd& information,
                                        const Eigen::VectorXd& estimate,
                                        const std::vector<int>& group) {
  const Eigen::Index m = information.rows();
  if (information.cols() != m || estimate.size() != m ||
      static_cast<Eigen::Index>(group.size()) != m) {
    throw Error(ErrorKind::kInternal, "EmpiricalBayesShrinkage: inconsistent sizes");
  }
  const Eigen::MatrixXd h = 0.5 * (information + information.transpose());
  int num_groups = 0;
  for (int g : group) num_groups = std::max(num_groups, g + 1);
  ShrinkageResult out;
  out.prior_variance.assign(static_cast<size_t>(num_groups), 0.0);
  out.error_variance.assign(static_cast<size_t>(num_groups), 0.0);
  // Covariance of the estimate (Jacobi-scaled inverse).
  Eigen::VectorXd d(m);
  for (Eigen::Index i = 0; i < m; ++i) d[i] = 1.0 / std::sqrt(std::max(h(i, i), 1e-300));
  const Eigen::MatrixXd v =
      ScaledSpdInverse(h, d, "empirical-Bayes shrinkage: the information is singular");
  const PenalisedBlock p = Penalised(v, estimate, group, num_groups, &out.error_variance);
  FitPriorVariances(p, out.error_variance, &out.prior_variance);
  Posterior(h, estimate, group, &out);
  return out;
}

}  // namespace chambercal
