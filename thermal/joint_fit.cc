#include "thermal/joint_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/QR>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "core/error.h"
#include "core/text_util.h"
#include "fit/fit_stage.h"
#include "thermal/cholmod_solve.h"
#include "thermal/compensator.h"

namespace chambercal {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// One pose mean of one sensor in the joint problem.
struct Observation {
  double dt = 0;                                    // pose temperature - t_ref [degC]
  Eigen::Vector3d y = Eigen::Vector3d::Zero();      // pose mean, output units
  Eigen::Matrix3d w = Eigen::Matrix3d::Identity();  // whitener, lower triangular
  // Known input (SI, platform frame); for an attitude pose the start
  // direction u0 (unit).
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  bool attitude = false;
  Eigen::Matrix<double, 3, 2> tangent = Eigen::Matrix<double, 3, 2>::Zero();
  int attitude_col = -1;
};

Eigen::Matrix3d PooledSampleCovariance(const Plateau& p, int si) {
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  double dof = 0;
  for (const PoseStats& s : p.poses) {
    if (s.n_samples < 2) continue;
    sum += static_cast<double>(s.n_samples - 1) * s.cov[si];
    dof += static_cast<double>(s.n_samples - 1);
  }
  return dof > 0 ? Eigen::Matrix3d(sum / dof) : Eigen::Matrix3d::Identity();
}

// W with W^T W = inv(cov), lower triangular (L^-1 of cov = L L^T).
Eigen::Matrix3d LowerWhitener(const Eigen::Matrix3d& cov) {
  Eigen::LLT<Eigen::Matrix3d> llt(cov);
  if (llt.info() != Eigen::Success) {
    return cov.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal();
  }
  return llt.matrixL().solve(Eigen::Matrix3d::Identity());
}

// Orthonormal basis of the plane orthogonal to the unit vector u.
Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& u) {
  Eigen::Vector3d a = std::abs(u.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  Eigen::Vector3d e1 = (a - a.dot(u) * u).normalized();
  Eigen::Vector3d e2 = u.cross(e1);
  Eigen::Matrix<double, 3, 2> e;
  e << e1, e2;
  return e;
}

// u(d) = (u0 + E d) / |u0 + E d| and du/dd.
Eigen::Vector3d Direction(const Observation& o, const double* d, Eigen::Matrix<double, 3, 2>* j) {
  const Eigen::Vector3d v = o.s + o.tangent * Eigen::Vector2d(d[0], d[1]);
  const double n = v.norm();
  const Eigen::Vector3d u = v / n;
  if (j) *j = (Eigen::Matrix3d::Identity() - u * u.transpose()) * o.tangent / n;
  return u;
}

bool IsAlpha(int j) { return j >= kAlphaXY; }

// Parameters whose derivative can be non-zero in whitened row `a` with a
// lower-triangular whitener: k and b of raw rows <= a, and every alpha (inv(T)
// couples all axes).
bool InRow(int a, int j) {
  if (IsAlpha(j)) return true;
  const int axis = j < kBx ? j - kKx : j - kBx;
  return axis <= a;
}

// One sensor's problem.
struct SensorProblem {
  Sensor sensor = Sensor::kAccel;
  std::vector<Observation> obs;
  double span = 1;  // temperature scale of the coefficients
  double gravity = 0;
  std::array<int, kNumParams> col{};              // first column of each free parameter, -1 held
  std::array<int, kNumParams> ncoef{};            // coefficients of each free parameter
  std::array<ParamPolynomial, kNumParams> fixed;  // values of the held parameters
  int num_coeffs = 0, num_nuisance = 0;
  std::array<std::vector<int>, 3> row_params;  // free parameters in each whitened row

  int NumParams() const { return num_coeffs + num_nuisance; }

  // Column layout for `n` coefficients per parameter (0: held at `fixed`):
  // the coefficients first, parameter by parameter, then two attitude
  // columns per attitude pose.
  void SetLayout(const std::array<int, kNumParams>& n) {
    num_coeffs = 0;
    for (int j = 0; j < kNumParams; ++j) {
      ncoef[j] = n[j];
      col[j] = n[j] > 0 ? num_coeffs : -1;
      num_coeffs += n[j];
    }
    for (int a = 0; a < 3; ++a) {
      row_params[a].clear();
      for (int j = 0; j < kNumParams; ++j) {
        if (n[j] > 0 && InRow(a, j)) row_params[a].push_back(j);
      }
    }
    num_nuisance = 0;
    for (Observation& o : obs) {
      if (!o.attitude) continue;
      o.attitude_col = num_coeffs + num_nuisance;
      num_nuisance += 2;
    }
  }

  // Unknowns of the current layout from span-scaled coefficients per
  // parameter (missing powers are 0) and attitudes (2 per attitude pose).
  std::vector<double> Pack(const std::array<std::vector<double>, kNumParams>& c,
                           const std::vector<double>& att) const {
    std::vector<double> x(static_cast<size_t>(NumParams()), 0.0);
    for (int j = 0; j < kNumParams; ++j) {
      for (int k = 0; k < ncoef[j] && k < static_cast<int>(c[j].size()); ++k) {
        x[static_cast<size_t>(col[j] + k)] = c[j][static_cast<size_t>(k)];
      }
    }
    std::copy(att.begin(), att.end(), x.begin() + num_coeffs);
    return x;
  }
  void Unpack(const std::vector<double>& x, std::array<std::vector<double>, kNumParams>* c,
              std::vector<double>* att) const {
    for (int j = 0; j < kNumParams; ++j) {
      (*c)[j].assign(x.begin() + std::max(col[j], 0), x.begin() + std::max(col[j], 0) + ncoef[j]);
    }
    att->assign(x.begin() + num_coeffs, x.end());
  }

  LeastSquaresProblem Problem() const {
    LeastSquaresProblem ls;
    ls.num_params = NumParams();
    ls.num_residuals = 3 * static_cast<int>(obs.size());
    Pattern(&ls.jac_rows, &ls.jac_cols);
    ls.evaluate = [this](const double* xx, double* r, double* jac) { return Evaluate(xx, r, jac); };
    return ls;
  }

  // Residuals and sparse Jacobian at x.
  bool Linearize(const std::vector<double>& x, Eigen::VectorXd* r,
                 Eigen::SparseMatrix<double>* jac) const {
    std::vector<int> rows, cols;
    Pattern(&rows, &cols);
    std::vector<double> jv(rows.size());
    r->resize(3 * static_cast<Eigen::Index>(obs.size()));
    if (!Evaluate(x.data(), r->data(), jv.data())) return false;
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(jv.size());
    for (size_t k = 0; k < jv.size(); ++k) trip.emplace_back(rows[k], cols[k], jv[k]);
    *jac = Eigen::SparseMatrix<double>(r->size(), NumParams());
    jac->setFromTriplets(trip.begin(), trip.end());
    return true;
  }

  ParamVector Theta(const double* x, double dt) const {
    ParamVector theta;
    const double u = dt / span;
    for (int j = 0; j < kNumParams; ++j) {
      if (col[j] < 0) {
        theta[j] = fixed[j].Evaluate(dt);
        continue;
      }
      double v = 0;
      for (int k = ncoef[j]; k-- > 0;) v = v * u + x[col[j] + k];
      theta[j] = v;
    }
    return theta;
  }

  void Pattern(std::vector<int>* rows, std::vector<int>* cols) const {
    for (size_t i = 0; i < obs.size(); ++i) {
      for (int a = 0; a < 3; ++a) {
        const int r = static_cast<int>(3 * i) + a;
        for (int j : row_params[a]) {
          for (int k = 0; k < ncoef[j]; ++k) {
            rows->push_back(r);
            cols->push_back(col[j] + k);
          }
        }
        if (obs[i].attitude) {
          for (int c = 0; c < 2; ++c) {
            rows->push_back(r);
            cols->push_back(obs[i].attitude_col + c);
          }
        }
      }
    }
  }

  // Residuals and (if jac) Jacobian values in the order of Pattern().
  bool Evaluate(const double* x, double* r, double* jac) const {
    double* jv = jac;
    for (size_t i = 0; i < obs.size(); ++i) {
      const Observation& o = obs[i];
      const SensorParams p = SensorParams::FromVector(Theta(x, o.dt));
      Eigen::Vector3d s = o.s;
      Eigen::Matrix<double, 3, 2> j_dir;
      if (o.attitude) s = gravity * Direction(o, x + o.attitude_col, jac ? &j_dir : nullptr);
      ParamJacobian j_theta;
      Eigen::Matrix3d j_true;
      const Eigen::Vector3d pred = p.Predict(s, jac ? &j_theta : nullptr, jac ? &j_true : nullptr);
      Eigen::Map<Eigen::Vector3d>(r + 3 * i) = o.w * (o.y - pred);
      if (!jac) continue;
      const Eigen::Matrix<double, 3, kNumParams> wj = -o.w * j_theta;
      Eigen::Matrix<double, 3, 2> wa;
      if (o.attitude) wa = -o.w * j_true * (gravity * j_dir);
      const double u = o.dt / span;
      for (int a = 0; a < 3; ++a) {
        for (int j : row_params[a]) {
          double pw = 1;
          for (int k = 0; k < ncoef[j]; ++k, pw *= u) *jv++ = wj(a, j) * pw;
        }
        if (o.attitude) {
          *jv++ = wa(a, 0);
          *jv++ = wa(a, 1);
        }
      }
    }
    for (int k = 0; k < 3 * static_cast<int>(obs.size()); ++k) {
      if (!std::isfinite(r[k])) return false;
    }
    return true;
  }
};

// Gauss-Newton on the attitude parameters alone (coefficients held): each
// attitude pose's 2 unknowns against its 3 residuals, 3 iterations (the
// start is the largest model's solution, a small step away).
void RefitAttitudes(const SensorProblem& prob, std::vector<double>* x) {
  if (prob.num_nuisance == 0) return;
  for (int it = 0; it < 3; ++it) {
    Eigen::VectorXd r;
    Eigen::SparseMatrix<double> jac;
    if (!prob.Linearize(*x, &r, &jac)) return;
    for (size_t i = 0; i < prob.obs.size(); ++i) {
      const Observation& o = prob.obs[i];
      if (!o.attitude) continue;
      Eigen::Matrix<double, 3, 2> a;
      for (int row = 0; row < 3; ++row) {
        for (int c = 0; c < 2; ++c)
          a(row, c) = jac.coeff(static_cast<Eigen::Index>(3 * i) + row, o.attitude_col + c);
      }
      const Eigen::Vector2d step =
          -(a.transpose() * a)
               .ldlt()
               .solve(a.transpose() * r.segment<3>(static_cast<Eigen::Index>(3 * i)));
      (*x)[static_cast<size_t>(o.attitude_col)] += step[0];
      (*x)[static_cast<size_t>(o.attitude_col) + 1] += step[1];
    }
  }
}

std::string PlateauName(const Plateau& p) { return "plateau " + std::to_string(p.index); }

// Columns `cols` of a sparse matrix, in that order.
Eigen::SparseMatrix<double> SelectColumns(const Eigen::SparseMatrix<double>& m,
                                          const std::vector<int>& cols) {
  std::vector<Eigen::Triplet<double>> trip;
  for (size_t k = 0; k < cols.size(); ++k) {
    for (Eigen::SparseMatrix<double>::InnerIterator it(m, cols[k]); it; ++it) {
      trip.emplace_back(static_cast<int>(it.row()), static_cast<int>(k), it.value());
    }
  }
  Eigen::SparseMatrix<double> out(m.rows(), static_cast<Eigen::Index>(cols.size()));
  out.setFromTriplets(trip.begin(), trip.end());
  return out;
}

// Score (Lagrange multiplier) statistic of adding each candidate column of
// `jac` to the columns `keep`, at residual r orthogonal to the kept columns:
// (a^T r)^2 / (a^T a - a^T J inv(J^T J) J^T a), with CHOLMOD on the kept
// normal equations. 0 for a candidate the kept columns explain.
std::vector<double> ScoreTests(const Eigen::SparseMatrix<double>& jac, const std::vector<int>& keep,
                               const std::vector<int>& candidates, const Eigen::VectorXd& r) {
  const Eigen::SparseMatrix<double> j = SelectColumns(jac, keep);
  const Eigen::SparseMatrix<double> a = SelectColumns(jac, candidates);
  const Eigen::SparseMatrix<double> h = (j.transpose() * j).pruned();
  Eigen::VectorXd d(h.cols());
  for (Eigen::Index c = 0; c < h.cols(); ++c)
    d[c] = 1.0 / std::sqrt(std::max(h.coeff(c, c), 1e-300));
  const Eigen::SparseMatrix<double> hs = d.asDiagonal() * h * d.asDiagonal();
  std::vector<double> out(candidates.size(), 0.0);
  const Eigen::MatrixXd v = Eigen::MatrixXd(j.transpose() * a);
  Eigen::MatrixXd hs_inv_dv;
  if (CholmodSolveSpd(hs, Eigen::MatrixXd(d.asDiagonal() * v), &hs_inv_dv) != CholmodStatus::kOk) {
    return out;
  }
  const Eigen::MatrixXd w = d.asDiagonal() * hs_inv_dv;
  for (size_t k = 0; k < candidates.size(); ++k) {
    const Eigen::VectorXd ak = a.col(static_cast<Eigen::Index>(k));
    const double denom =
        ak.squaredNorm() -
        v.col(static_cast<Eigen::Index>(k)).dot(w.col(static_cast<Eigen::Index>(k)));
    if (!(denom > 1e-12 * ak.squaredNorm())) continue;
    const double g = ak.dot(r);
    out[k] = g * g / denom;
  }
  return out;
}

// The joint-AIC order selection (JointOptions::Selection::kJointAic) on the
// linearisation at the largest model: coefficients c (its solution, columns
// col[j] .. col[j] + full_n[j] - 1 of parameter j, -1 for held parameters)
// with information h (coefficient block, nuisance profiled out). A model
// keeping the coefficient set S has chi2(S) - chi2(full) = c^T h c -
// g_S^T inv(h_SS) g_S with g = h c, and linear solution inv(h_SS) g_S.
struct JointSelection {
  std::array<int, kNumParams> n{};  // selected coefficient counts
  int steps = 0;                    // accepted moves of the stepwise search
  double aic_drop = 0;              // AIC(start orders) - AIC(selected)
  // The estimate in the full layout (0 for dropped powers) and its
  // covariance: the selected model's, or with averaging the Akaike-weighted
  // average over the selected model and its neighbours and the unconditional
  // covariance sum_m w_m (C_m + (c_m - c_avg)(c_m - c_avg)^T).
  Eigen::VectorXd c;
  Eigen::MatrixXd cov;
  int models = 1;              // models averaged
  double selected_weight = 1;  // Akaike weight of the selected model
  double effective = 0;        // coefficients: |S|, or sum_m w_m |S_m| with averaging
};

// Starting from `n` (coefficients per parameter), each step moves the one
// parameter, to any count 1..full_n[j], that lowers chi2(S) + price |S| the
// most, until no move lowers it. With `average`, the estimate is averaged
// over the selected model and every model that differs from it in the
// counts of up to `radius` (1 or 2) parameters, with Akaike weights
// exp(-AIC/2).
JointSelection SelectJointOrders(const Eigen::MatrixXd& h, const Eigen::VectorXd& c,
                                 const std::array<int, kNumParams>& col,
                                 const std::array<int, kNumParams>& full_n,
                                 std::array<int, kNumParams> n, double price, bool average,
                                 int radius) {
  // Jacobi scaling (the criterion does not depend on the units).
  const Eigen::Index m = h.rows();
  Eigen::VectorXd d(m);
  for (Eigen::Index i = 0; i < m; ++i) d[i] = 1.0 / std::sqrt(std::max(h(i, i), 1e-300));
  const Eigen::MatrixXd hs = d.asDiagonal() * h * d.asDiagonal();
  const Eigen::VectorXd g = hs * c.cwiseQuotient(d);
  // AIC(S) - chi2(full) - c^T h c; +inf when h_SS is not positive definite.
  // Optionally the linear solution and its covariance in the full layout.
  auto evaluate = [&](const std::array<int, kNumParams>& counts, Eigen::VectorXd* solution,
                      Eigen::MatrixXd* covariance) {
    std::vector<Eigen::Index> idx;
    for (int j = 0; j < kNumParams; ++j) {
      for (int k = 0; k < counts[j] && col[j] >= 0; ++k) idx.push_back(col[j] + k);
    }
    const Eigen::Index ns = static_cast<Eigen::Index>(idx.size());
    Eigen::MatrixXd hss(ns, ns);
    Eigen::VectorXd gs(ns);
    for (Eigen::Index a = 0; a < ns; ++a) {
      gs[a] = g[idx[static_cast<size_t>(a)]];
      for (Eigen::Index b = 0; b < ns; ++b) {
        hss(a, b) = hs(idx[static_cast<size_t>(a)], idx[static_cast<size_t>(b)]);
      }
    }
    Eigen::LLT<Eigen::MatrixXd> llt(hss);
    if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const Eigen::VectorXd sol = llt.solve(gs);
    if (solution) {
      solution->setZero(m);
      for (Eigen::Index a = 0; a < ns; ++a) {
        (*solution)[idx[static_cast<size_t>(a)]] = sol[a] * d[idx[static_cast<size_t>(a)]];
      }
    }
    if (covariance) {
      const Eigen::MatrixXd inv = llt.solve(Eigen::MatrixXd::Identity(ns, ns));
      covariance->setZero(m, m);
      for (Eigen::Index a = 0; a < ns; ++a) {
        for (Eigen::Index b = 0; b < ns; ++b) {
          const Eigen::Index ia = idx[static_cast<size_t>(a)], ib = idx[static_cast<size_t>(b)];
          (*covariance)(ia, ib) = inv(a, b) * d[ia] * d[ib];
        }
      }
    }
    return -gs.dot(sol) + price * static_cast<double>(ns);
  };
  auto size = [&](const std::array<int, kNumParams>& counts) {
    double total = 0;
    for (int j = 0; j < kNumParams; ++j) total += col[j] >= 0 ? counts[j] : 0;
    return total;
  };
  for (int j = 0; j < kNumParams; ++j) {
    if (col[j] >= 0) n[j] = std::clamp(n[j], 1, full_n[j]);
  }
  JointSelection out;
  const double start = evaluate(n, nullptr, nullptr);
  double best = start;
  for (;;) {
    // Round-off margin: a move must lower the criterion by more than this.
    const double margin = 1e-9 * (1 + std::abs(best));
    double step_best = best;
    int step_j = -1, step_n = 0;
    for (int j = 0; j < kNumParams; ++j) {
      if (col[j] < 0) continue;
      for (int k = 1; k <= full_n[j]; ++k) {
        if (k == n[j]) continue;
        std::array<int, kNumParams> trial = n;
        trial[j] = k;
        const double v = evaluate(trial, nullptr, nullptr);
        if (v < step_best - margin) {
          step_best = v;
          step_j = j;
          step_n = k;
        }
      }
    }
    if (step_j < 0) break;
    n[step_j] = step_n;
    best = step_best;
    ++out.steps;
  }
  out.n = n;
  out.aic_drop = start - best;
  evaluate(n, &out.c, &out.cov);
  out.effective = size(n);
  if (!average) return out;

  // Akaike weights over the selected model and its neighbours: one
  // parameter's count changed, then (radius 2) two parameters' counts.
  std::vector<Eigen::VectorXd> sols;
  std::vector<Eigen::MatrixXd> covs;
  std::vector<double> weights, sizes;
  sols.push_back(out.c);
  covs.push_back(out.cov);
  weights.push_back(1.0);
  sizes.push_back(size(n));
  // Evaluates a neighbouring model and adds it with its Akaike weight; v >=
  // best (the search stopped), so every weight is <= 1.
  const auto add = [&](const std::array<int, kNumParams>& trial) {
    Eigen::VectorXd sol;
    Eigen::MatrixXd cov;
    const double v = evaluate(trial, &sol, &cov);
    if (!std::isfinite(v)) return;
    weights.push_back(std::exp(-0.5 * (v - best)));
    sizes.push_back(size(trial));
    sols.push_back(sol);
    covs.push_back(cov);
  };
  for (int j = 0; j < kNumParams; ++j) {
    if (col[j] < 0) continue;
    for (int k = 1; k <= full_n[j]; ++k) {
      if (k == n[j]) continue;
      std::array<int, kNumParams> trial = n;
      trial[j] = k;
      add(trial);
    }
  }
  if (radius >= 2) {
    for (int j = 0; j < kNumParams; ++j) {
      if (col[j] < 0) continue;
      for (int j2 = j + 1; j2 < kNumParams; ++j2) {
        if (col[j2] < 0) continue;
        for (int k = 1; k <= full_n[j]; ++k) {
          if (k == n[j]) continue;
          for (int k2 = 1; k2 <= full_n[j2]; ++k2) {
            if (k2 == n[j2]) continue;
            std::array<int, kNumParams> trial = n;
            trial[j] = k;
            trial[j2] = k2;
            add(trial);
          }
        }
      }
    }
  }
  double total = 0;
  for (double w : weights) total += w;
  Eigen::VectorXd avg = Eigen::VectorXd::Zero(m);
  out.effective = 0;
  for (size_t i = 0; i < sols.size(); ++i) {
    avg += weights[i] / total * sols[i];
    out.effective += weights[i] / total * sizes[i];
  }
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(m, m);
  for (size_t i = 0; i < sols.size(); ++i) {
    const Eigen::VectorXd dev = sols[i] - avg;
    cov += weights[i] / total * (covs[i] + dev * dev.transpose());
  }
  out.c = avg;
  out.cov = 0.5 * (cov + cov.transpose());
  out.models = static_cast<int>(sols.size());
  out.selected_weight = weights[0] / total;
  return out;
}

}  // namespace

std::string JointSummary::BriefReport() const {
  std::ostringstream s;
  s << "joint refinement (" << mode << "): " << plateaus << " plateaus";
  for (Sensor which : kSensors) {
    const JointSensorSummary& q = sensor[static_cast<int>(which)];
    s << "; " << SensorName(which) << " " << q.poses << " poses, " << q.coefficients
      << " coefficients";
    if (q.nuisance) s << " + " << q.nuisance << " attitude parameters";
    if (q.prior_to_error[0] > -1 || q.prior_to_error[3] > -1 || q.prior_to_error[6] > -1) {
      s << " (empirical-Bayes shrinkage, effective "
        << FormatDouble(std::round(q.effective_coefficients * 10) / 10)
        << "; prior / error by power 1..3:";
      constexpr const char* kFamily[3] = {"k", "b", "alpha"};
      for (int f = 0; f < 3; ++f) {
        if (q.prior_to_error[3 * f] < 0) continue;
        s << " " << kFamily[f];
        for (int k = 0; k < 3 && q.prior_to_error[3 * f + k] >= 0; ++k) {
          s << (k ? "/" : " ") << FormatDouble(std::round(q.prior_to_error[3 * f + k] * 10) / 10);
        }
      }
      s << ")";
    } else if (q.averaged_models > 1) {
      s << " (average of " << q.averaged_models << " models by joint AIC, selected weight "
        << FormatDouble(std::round(q.selected_weight * 1000) / 1000) << ", effective "
        << FormatDouble(std::round(q.effective_coefficients * 10) / 10) << ")";
    } else if (q.averaged_models == 1) {
      s << " (joint AIC, " << q.selection_steps << " steps; orders: " << q.order_increases
        << " raised, " << q.order_decreases << " lowered)";
    } else if (q.order_increases || q.order_decreases) {
      s << " (orders: " << q.order_increases << " raised, " << q.order_decreases << " lowered)";
    }
    s << ", chi2 " << q.initial_chi2 << " -> " << q.chi2 << " (" << q.status << ", " << q.iterations
      << " iterations, " << q.solve_seconds << " s + covariance " << q.covariance_seconds << " s)";
  }
  for (const auto& w : warnings) s << "\n  warning: " << w;
  return s.str();
}

Eigen::MatrixXd CoefficientCovarianceFromJacobian(const Eigen::SparseMatrix<double>& jacobian,
                                                  int num_coeffs) {
  const Eigen::Index n = jacobian.cols();
  if (num_coeffs < 0 || num_coeffs > n) {
    throw Error(ErrorKind::kInternal, "num_coeffs out of range");
  }
  const Eigen::SparseMatrix<double> h = (jacobian.transpose() * jacobian).pruned();
  // Jacobi scaling: unit diagonal, so the factorisation does not depend on
  // the units of the unknowns (counts, radians, scaled coefficients).
  Eigen::VectorXd d(n);
  for (Eigen::Index c = 0; c < n; ++c) {
    const double hc = h.coeff(c, c);
    if (!(hc > 0)) {
      throw Error(ErrorKind::kNumerical,
                  "unknown " + std::to_string(c) + " does not enter the residuals",
                  "the poses do not determine every coefficient");
    }
    d[c] = 1.0 / std::sqrt(hc);
  }
  const Eigen::SparseMatrix<double> hs = d.asDiagonal() * h * d.asDiagonal();
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, num_coeffs);
  for (int c = 0; c < num_coeffs; ++c) rhs(c, c) = 1.0;
  Eigen::MatrixXd cols;
  const CholmodStatus status = CholmodSolveSpd(hs, rhs, &cols);
  if (status == CholmodStatus::kNotPositiveDefinite) {
    throw Error(ErrorKind::kNumerical,
                "the information matrix is singular (coefficients not determined)",
                "add plateaus or poses, or lower the polynomial orders");
  }
  if (status != CholmodStatus::kOk || !cols.allFinite()) {
    throw Error(ErrorKind::kNumerical, "covariance solve failed",
                "the information matrix is (nearly) singular");
  }
  const Eigen::VectorXd dc = d.head(num_coeffs);
  Eigen::MatrixXd cov = dc.asDiagonal() * cols.topRows(num_coeffs) * dc.asDiagonal();
  return 0.5 * (cov + cov.transpose());
}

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
  std::vector<Eigen::Index> pen;
  for (Eigen::Index i = 0; i < m; ++i) {
    if (group[static_cast<size_t>(i)] >= 0) pen.push_back(i);
  }
  const Eigen::Index np = static_cast<Eigen::Index>(pen.size());
  Eigen::MatrixXd vgg(np, np);
  Eigen::VectorXd cg(np);
  std::vector<int> g_of(static_cast<size_t>(np)), count(static_cast<size_t>(num_groups), 0);
  for (Eigen::Index a = 0; a < np; ++a) {
    const Eigen::Index ia = pen[static_cast<size_t>(a)];
    cg[a] = estimate[ia];
    for (Eigen::Index b = 0; b < np; ++b) vgg(a, b) = v(ia, pen[static_cast<size_t>(b)]);
    const int g = group[static_cast<size_t>(ia)];
    g_of[static_cast<size_t>(a)] = g;
    out.error_variance[static_cast<size_t>(g)] += vgg(a, a);
    ++count[static_cast<size_t>(g)];
  }
  for (int g = 0; g < num_groups; ++g) {
    if (count[static_cast<size_t>(g)]) {
      out.error_variance[static_cast<size_t>(g)] /= count[static_cast<size_t>(g)];
    }
  }
  // -2 log marginal likelihood of the penalised estimates (+ constant):
  // log det(S) + c_G^T inv(S) c_G, S = v_GG + diag(tau^2).
  std::vector<double>& tau2 = out.prior_variance;
  auto nll = [&]() {
    Eigen::MatrixXd sm = vgg;
    for (Eigen::Index a = 0; a < np; ++a)
      sm(a, a) += tau2[static_cast<size_t>(g_of[static_cast<size_t>(a)])];
    const Eigen::VectorXd e = sm.diagonal().cwiseSqrt().cwiseInverse();
    Eigen::LLT<Eigen::MatrixXd> llt(e.asDiagonal() * sm * e.asDiagonal());
    if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const Eigen::VectorXd z = e.cwiseProduct(cg);
    double logdet = -2 * e.array().log().sum();
    for (Eigen::Index a = 0; a < np; ++a) logdet += 2 * std::log(llt.matrixL()(a, a));
    return logdet + z.dot(llt.solve(z));
  };
  // Coordinate search in x = log10(tau_g^2 / error_variance_g): a grid
  // (0 and 10^-3 .. 10^10 in steps of 0.25) for the bracket, then golden
  // section to 0.002 decades; sweeps over the groups until none moves by
  // more than 0.01 decades (at most 8).
  for (int g = 0; g < num_groups; ++g)
    tau2[static_cast<size_t>(g)] = out.error_variance[static_cast<size_t>(g)];
  for (int sweep = 0; sweep < 8; ++sweep) {
    bool moved = false;
    for (int g = 0; g < num_groups; ++g) {
      if (!count[static_cast<size_t>(g)]) continue;
      double& t = tau2[static_cast<size_t>(g)];
      const double scale = out.error_variance[static_cast<size_t>(g)];
      const double before = t;
      auto at = [&](double x) {
        t = scale * std::pow(10.0, x);
        return nll();
      };
      t = 0;
      double best = nll(), best_x = -std::numeric_limits<double>::infinity();
      constexpr double kLo = -3, kHi = 10, kStep = 0.25;
      for (double x = kLo; x <= kHi + 1e-9; x += kStep) {
        const double f = at(x);
        if (f < best) {
          best = f;
          best_x = x;
        }
      }
      if (std::isfinite(best_x)) {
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
      } else {
        t = 0;
      }
      const bool same = (before == 0 && t == 0) ||
                        (before > 0 && t > 0 && std::abs(std::log10(t / before)) < 0.01);
      moved = moved || !same;
    }
    if (!moved) break;
  }
  // Posterior over the coefficients whose prior is not a point mass at 0.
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
  out.mean.setZero(m);
  out.covariance.setZero(m, m);
  for (Eigen::Index a = 0; a < ns; ++a) {
    out.mean[idx[static_cast<size_t>(a)]] = sol[a];
    for (Eigen::Index b = 0; b < ns; ++b) {
      out.covariance(idx[static_cast<size_t>(a)], idx[static_cast<size_t>(b)]) = inv(a, b);
    }
  }
  out.covariance = 0.5 * (out.covariance + out.covariance.transpose());
  out.effective_coefficients = (inv * hss).trace();
  return out;
}

SensorParams UpperTriangularGauge(const SensorParams& params, Eigen::Matrix3d* rotation) {
  // inv(M) = T inv(K); in the frame s' = R s: inv(M') = R T inv(K) = T' inv(K')
  // with T' unit upper triangular, i.e. the QR factorisation inv(M) = Q Rf,
  // R = Q^T (signs chosen so that diag(Rf) > 0).
  const Eigen::Matrix3d a = params.T() * params.k.cwiseInverse().asDiagonal();
  Eigen::HouseholderQR<Eigen::Matrix3d> qr(a);
  Eigen::Matrix3d q = qr.householderQ();
  Eigen::Matrix3d rf = qr.matrixQR().triangularView<Eigen::Upper>();
  for (int i = 0; i < 3; ++i) {
    if (rf(i, i) < 0) {
      rf.row(i) *= -1;
      q.col(i) *= -1;
    }
  }
  SensorParams out;
  out.b = params.b;
  out.k = rf.diagonal().cwiseInverse();
  const Eigen::Matrix3d t = rf * out.k.asDiagonal();
  out.alpha << -t(2, 0), t(1, 0), t(2, 1), -t(0, 1), -t(1, 2), t(0, 2);
  out.alpha[0] = out.alpha[1] = out.alpha[2] = 0;  // exactly zero (round-off)
  if (rotation) *rotation = q.transpose();
  return out;
}

ThermalModel RefineThermalModel(const JointOptions& options, const PlateausArtifact& in,
                                const FitArtifact* fit, const ThermalModel& start,
                                JointSummary* summary) {
  const auto t0 = Clock::now();
  JointSummary local;
  JointSummary& sum = summary ? *summary : local;
  sum = JointSummary{};
  const bool reference_free = options.mode == JointOptions::Mode::kReferenceFree;
  sum.mode = reference_free ? "reference_free" : "known_orientation";

  const double g = options.gravity_mps2 > 0 ? options.gravity_mps2 : in.gravity_mps2;
  if (!(g > 9 && g < 10.5)) {
    throw Error(ErrorKind::kUsage, "local gravity " + std::to_string(g) + " m/s^2 is implausible",
                "pass --gravity or --latitude-deg/--height-m to ingest, or --gravity to thermal");
  }
  for (Sensor s : kSensors) {
    if (in.units[static_cast<int>(s)] != start.units[static_cast<int>(s)]) {
      throw Error(ErrorKind::kInput,
                  std::string(SensorName(s)) + " units differ: plateaus.json has '" +
                      in.units[static_cast<int>(s)] + "', the model '" +
                      start.units[static_cast<int>(s)] + "'",
                  "pass the plateaus.json the fit and model were made from");
    }
  }
  std::array<int, 3> gauge_index{-1, -1, -1};
  std::vector<std::string> gauge_names;
  if (reference_free) {
    if (options.gauge.size() != 3) {
      throw Error(ErrorKind::kUsage, "the reference-free gauge must name 3 misalignment angles");
    }
    std::set<int> pairs;
    for (size_t k = 0; k < 3; ++k) {
      const int j = ParamIndex(options.gauge[k]);
      if (j < kAlphaXY) {
        throw Error(ErrorKind::kUsage, "gauge parameter '" + options.gauge[k] + "' is not an alpha",
                    "name three of alpha_xy alpha_xz alpha_yx alpha_yz alpha_zx alpha_zy");
      }
      // A rotation about z moves alpha_yz and alpha_xz, about y alpha_zy and
      // alpha_xy, about x alpha_zx and alpha_yx.
      const int pair = (j == kAlphaYZ || j == kAlphaXZ)   ? 0
                       : (j == kAlphaZY || j == kAlphaXY) ? 1
                                                          : 2;
      pairs.insert(pair);
      gauge_index[k] = j;
    }
    if (pairs.size() != 3) {
      throw Error(ErrorKind::kUsage,
                  "the gauge must hold one angle of each pair {alpha_yz, alpha_xz}, {alpha_zy, "
                  "alpha_xy}, {alpha_zx, alpha_yx}",
                  "e.g. alpha_xy alpha_xz alpha_yx");
    }
    gauge_names = options.gauge;
  }

  // Plateaus and training flags.
  std::map<int, const PlateauFit*> fit_of;
  if (fit) {
    for (const PlateauFit& p : fit->plateaus) fit_of[p.plateau] = &p;
  }
  std::vector<const Plateau*> plateaus;
  for (const Plateau& p : in.plateaus) {
    if (!options.plateaus.empty() && std::find(options.plateaus.begin(), options.plateaus.end(),
                                               p.index) == options.plateaus.end()) {
      continue;
    }
    if (!p.temp_known) {
      throw Error(ErrorKind::kInput, PlateauName(p) + " has no temperature",
                  "a temperature model needs a log with a temp_c column");
    }
    plateaus.push_back(&p);
  }
  // The span guard of the two-stage model (thermal_fit.h), on the plateaus
  // used here; a constant start stays constant.
  const bool constant = start.method == "constant";
  if (plateaus.empty()) {
    throw Error(ErrorKind::kInput, "joint refinement: no plateau to refine on",
                "pass the plateaus.json of the whole sweep");
  }
  double t_lo = std::numeric_limits<double>::infinity(), t_hi = -t_lo;
  for (const Plateau* p : plateaus) {
    t_lo = std::min(t_lo, p->temp_c);
    t_hi = std::max(t_hi, p->temp_c);
  }
  if (!constant && (plateaus.size() < 2 || t_hi - t_lo < options.min_span_c)) {
    throw Error(ErrorKind::kInput,
                "joint refinement: " + std::to_string(plateaus.size()) + " plateau" +
                    (plateaus.size() == 1 ? "" : "s") + " spanning " + FormatDouble(t_hi - t_lo) +
                    " degC (a temperature model needs at least 2 plateaus " +
                    FormatDouble(options.min_span_c) + " degC apart)",
                "pass the plateaus.json of the whole sweep, or write a constant model "
                "(thermal --constant)");
  }
  sum.plateaus = static_cast<int>(plateaus.size());

  ThermalModel out = start;
  out.method = constant ? "constant" : "joint";
  JointReport report;
  report.mode = sum.mode;
  report.gauge_fixed = gauge_names;
  report.plateaus = sum.plateaus;

  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    const auto ts = Clock::now();
    JointSensorSummary& ss = sum.sensor[si];
    SensorProblem prob;
    prob.sensor = sensor;
    prob.gravity = g;
    const bool attitudes = reference_free && sensor == Sensor::kAccel;
    const double floor = options.variance_floor >= 0
                             ? options.variance_floor
                             : (in.units[si] == "counts" ? 1.0 / 12.0 : 0.0);

    // Held parameters: the gauge, and those the start holds (zero variance).
    std::array<bool, kNumParams> held{};
    for (int j = 0; j < kNumParams; ++j) {
      const ParamPolynomial& p = start.params[si][j];
      held[j] = p.covariance.size() > 0 && p.covariance.cwiseAbs().maxCoeff() == 0;
      prob.fixed[j] = p;
    }
    if (attitudes) {
      for (int j : gauge_index) {
        held[j] = true;
        prob.fixed[j] = ParamPolynomial{};
        prob.fixed[j].coeffs = {0.0};
        prob.fixed[j].covariance = Eigen::MatrixXd::Zero(1, 1);
      }
    }

    // Start parameters at a temperature, with the gauge applied.
    auto start_at = [&](double dt) {
      ParamVector theta;
      for (int j = 0; j < kNumParams; ++j) {
        theta[j] = held[j] ? prob.fixed[j].Evaluate(dt) : start.params[si][j].Evaluate(dt);
      }
      return SensorParams::FromVector(theta);
    };

    bool any_rate = false;
    for (const Plateau* p : plateaus) {
      const Eigen::Matrix3d pooled = PooledSampleCovariance(*p, si);
      const PlateauFit* pf = fit_of.count(p->index) ? fit_of[p->index] : nullptr;
      if (fit && options.poses == JointOptions::PoseSelection::kTraining) {
        if (!pf || pf->sensor[si].residuals.size() != p->poses.size()) {
          throw Error(ErrorKind::kInput,
                      PlateauName(*p) + " of plateaus.json has no matching plateau fit in fit.json",
                      "pass the fit.json made from this plateaus.json, or use all poses");
        }
      }
      for (size_t k = 0; k < p->poses.size(); ++k) {
        const PoseStats& ps = p->poses[k];
        if (fit && pf && options.poses == JointOptions::PoseSelection::kTraining) {
          const PoseResidual& res = pf->sensor[si].residuals[k];
          if (res.pose != ps.pose) {
            throw Error(ErrorKind::kInput,
                        PlateauName(*p) + ": pose " + std::to_string(k) + " is id " +
                            std::to_string(ps.pose) + " in plateaus.json but " +
                            std::to_string(res.pose) + " in fit.json",
                        "pass the fit.json made from this plateaus.json");
          }
          if (!res.train) continue;
        }
        if (ps.n_samples < 1) continue;
        Observation o;
        o.dt = ps.temp_c - start.t_ref_c;
        o.y = ps.mean[si];
        Eigen::Matrix3d sample =
            options.weighting == StaticFitOptions::Weighting::kPooled ? pooled : ps.cov[si];
        for (int a = 0; a < 3; ++a) sample(a, a) = std::max(sample(a, a), floor);
        o.w = LowerWhitener(sample / static_cast<double>(ps.n_samples));
        const int idx = in.plan.Find(ps.pose);
        if (attitudes) {
          o.attitude = true;
          const Eigen::Vector3d c = start_at(o.dt).Correct(o.y);
          if (!(c.norm() > 0.5 * g)) {
            throw Error(ErrorKind::kInput,
                        PlateauName(*p) + ": pose " + std::to_string(ps.pose) +
                            " does not look static (calibrated |a| = " + std::to_string(c.norm()) +
                            " m/s^2)",
                        "check the pose segmentation of ingest");
          }
          o.s = c.normalized();
          o.tangent = TangentBasis(o.s);
        } else if (reference_free) {
          // Gyroscope, reference-free: the platform frame is the
          // accelerometer's gauge frame, in which a plan's rates are not
          // known; static poses (zero rate in any frame) only.
          if (idx >= 0 && !in.plan.poses[static_cast<size_t>(idx)].IsStatic()) continue;
          o.s.setZero();
        } else if (idx >= 0) {
          o.s = TrueInput(sensor, in.plan.poses[static_cast<size_t>(idx)], g);
        } else {
          throw Error(ErrorKind::kInput,
                      PlateauName(*p) + " has pose id " + std::to_string(ps.pose) +
                          ", which is not in the pose plan",
                      "known-orientation refinement needs every pose in the plan; use "
                      "reference-free mode for logs without pose ids");
        }
        if (!o.attitude && o.s.squaredNorm() > 0) any_rate = true;
        prob.obs.push_back(o);
      }
    }
    if (prob.obs.empty()) {
      throw Error(ErrorKind::kInput, std::string(SensorName(sensor)) + ": no poses to refine on",
                  "check the plateaus and the train/test split");
    }
    if (sensor == Sensor::kGyro && !any_rate) {
      // Static poses only: K and T do not enter (zero input); refine b only.
      for (int j = 0; j < kNumParams; ++j) {
        if (j < kBx || j > kBz) held[j] = true;
      }
      sum.warnings.push_back(
          "gyro: no pose with a known rate, only the bias polynomials are refined (the others "
          "are the start's)");
    }

    for (const Observation& o : prob.obs) prob.span = std::max(prob.span, std::abs(o.dt));
    ss.poses = static_cast<int>(prob.obs.size());

    // Start: the two-stage coefficients (span-scaled), attitudes at u0.
    std::array<int, kNumParams> n{};
    std::array<std::vector<double>, kNumParams> coef;
    for (int j = 0; j < kNumParams; ++j) {
      if (held[j]) continue;
      n[j] = static_cast<int>(start.params[si][j].coeffs.size());
      for (int k = 0; k < n[j]; ++k) {
        coef[j].push_back(start.params[si][j].coeffs[static_cast<size_t>(k)] *
                          std::pow(prob.span, k));
      }
    }
    const std::array<int, kNumParams> start_n = n;
    std::vector<double> att;
    int max_coeffs = options.max_order + 1;
    max_coeffs = std::min(max_coeffs, static_cast<int>(plateaus.size()) - 1);
    SolverOptions solver = options.solver;
    solver.start_is_near_optimum = true;
    std::vector<double> x;
    // One Ipopt solve at the coefficient counts `counts`, from coef / att;
    // false when the residuals cannot determine the unknowns.
    bool first_solve = true;
    auto solve = [&](const std::array<int, kNumParams>& counts, bool throw_if_undetermined) {
      prob.SetLayout(counts);
      if (att.empty()) att.assign(static_cast<size_t>(prob.num_nuisance), 0.0);
      x = prob.Pack(coef, att);
      const LeastSquaresProblem ls = prob.Problem();
      if (ls.num_residuals <= ls.num_params) {
        if (!throw_if_undetermined) return false;
        throw Error(ErrorKind::kNumerical,
                    std::string(SensorName(sensor)) + ": " + std::to_string(ls.num_residuals) +
                        " residuals cannot determine " + std::to_string(ls.num_params) +
                        " unknowns",
                    "add plateaus or poses, or lower the polynomial orders");
      }
      const SolverSummary sol = SolveLeastSquares(solver, ls, &x);
      if (first_solve) {
        ss.initial_chi2 = 2 * sol.initial_cost;
        ss.derivative_check_errors = sol.derivative_check_errors;
        first_solve = false;
      }
      ss.iterations += sol.iterations;
      ss.status = sol.Status();
      if (!sol.IsSolutionUsable()) {
        throw Error(
            ErrorKind::kNumerical,
            std::string(SensorName(sensor)) + ": joint refinement failed: " + sol.BriefReport(),
            "use the two-stage model (without --joint), or check the plateaus");
      }
      prob.Unpack(x, &coef, &att);
      return true;
    };

    const bool select = options.grow_orders && !constant;
    // With model averaging: the averaged estimate's covariance (unknowns of
    // the full layout); the estimate is not re-solved.
    std::optional<Eigen::MatrixXd> averaged_cov;
    bool score_growth = select && options.selection == JointOptions::Selection::kScoreGrowth;
    if (select && (options.selection == JointOptions::Selection::kJointAic ||
                   options.selection == JointOptions::Selection::kEmpiricalBayes)) {
      // The largest model, its linearisation, the stepwise AIC search, and
      // the start of the selected model (its linear solution).
      std::array<int, kNumParams> full_n{};
      for (int j = 0; j < kNumParams; ++j) {
        if (n[j] > 0) full_n[j] = std::max(n[j], max_coeffs);
      }
      bool selected = false;
      std::string why = "the poses cannot determine it";
      bool solved = false;
      try {
        solved = solve(full_n, false);
      } catch (const Error& err) {
        why = err.message();
      }
      if (solved) {
        Eigen::VectorXd r;
        Eigen::SparseMatrix<double> jac;
        if (prob.Linearize(x, &r, &jac)) {
          try {
            const Eigen::MatrixXd cov = CoefficientCovarianceFromJacobian(jac, prob.num_coeffs);
            Eigen::VectorXd e = cov.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
            const Eigen::MatrixXd cs = e.asDiagonal() * cov * e.asDiagonal();
            Eigen::LDLT<Eigen::MatrixXd> ldlt(cs);
            if (ldlt.info() == Eigen::Success && ldlt.isPositive()) {
              const Eigen::MatrixXd h =
                  e.asDiagonal() *
                  Eigen::MatrixXd(ldlt.solve(Eigen::MatrixXd::Identity(cs.rows(), cs.cols()))) *
                  e.asDiagonal();
              const Eigen::VectorXd c =
                  Eigen::Map<const Eigen::VectorXd>(x.data(), prob.num_coeffs);
              JointSelection sel;
              const bool eb = options.selection == JointOptions::Selection::kEmpiricalBayes;
              if (eb) {
                // Groups: family (k, b, alpha) x power (1..max_order); the
                // constants are free.
                std::vector<int> group(static_cast<size_t>(prob.num_coeffs), -1);
                for (int j = 0; j < kNumParams; ++j) {
                  if (prob.col[j] < 0) continue;
                  const int family = j <= kKz ? 0 : (j <= kBz ? 1 : 2);
                  if (family < 2 &&
                      options.shrink_groups == JointOptions::ShrinkGroups::kMisalignment) {
                    continue;
                  }
                  for (int k = 1; k < full_n[j]; ++k) {
                    group[static_cast<size_t>(prob.col[j] + k)] = 3 * family + k - 1;
                  }
                }
                const ShrinkageResult shrunk = EmpiricalBayesShrinkage(h, c, group);
                sel.c = shrunk.mean;
                sel.cov = shrunk.covariance;
                sel.effective = shrunk.effective_coefficients;
                sel.models = 0;
                sel.selected_weight = 0;
                for (size_t g = 0; g < shrunk.prior_variance.size() && g < 9; ++g) {
                  if (shrunk.error_variance[g] > 0) {
                    ss.prior_to_error[g] =
                        std::sqrt(shrunk.prior_variance[g] / shrunk.error_variance[g]);
                  }
                }
                sel.n = full_n;
              } else {
                sel = SelectJointOrders(0.5 * (h + h.transpose()), c, prob.col, full_n, n,
                                        options.grow_threshold, options.average_models,
                                        options.average_radius);
              }
              ss.selection_steps = sel.steps;
              ss.averaged_models = sel.models;
              ss.selected_weight = sel.selected_weight;
              ss.effective_coefficients = sel.effective;
              const std::array<int, kNumParams> chosen =
                  options.average_models || eb ? full_n : sel.n;
              for (int j = 0; j < kNumParams; ++j) {
                if (prob.col[j] < 0) continue;
                coef[j].assign(static_cast<size_t>(chosen[j]), 0.0);
                for (int k = 0; k < chosen[j]; ++k) {
                  coef[j][static_cast<size_t>(k)] = sel.c[prob.col[j] + k];
                }
              }
              if (options.average_models || eb) averaged_cov = sel.cov;
              n = chosen;
              selected = true;
            } else {
              why = "its information matrix is singular";
            }
          } catch (const Error& err) {
            why = err.message();
          }
        }
      }
      if (!selected) {
        sum.warnings.push_back(std::string(SensorName(sensor)) +
                               ": joint order selection needs the model of order " +
                               std::to_string(max_coeffs - 1) + ", but " + why +
                               "; orders grown by score tests from the start's instead");
        score_growth = true;
        for (int j = 0; j < kNumParams; ++j) {
          if (coef[j].size() > static_cast<size_t>(start_n[j])) {
            coef[j].resize(static_cast<size_t>(start_n[j]));
          }
        }
      }
    }
    std::string selection_name = "start";
    if (score_growth) {
      selection_name = "score_growth";
    } else if (select && options.selection == JointOptions::Selection::kEmpiricalBayes) {
      selection_name = "empirical_bayes";
    } else if (select) {
      selection_name = options.average_models ? "joint_aic_average" : "joint_aic";
    }
    for (int round = 0;; ++round) {
      if (averaged_cov) {
        // The averaged coefficients are kept; attitudes (reference-free)
        // re-fitted to them by Gauss-Newton, pose by pose.
        prob.SetLayout(n);
        x = prob.Pack(coef, att);
        RefitAttitudes(prob, &x);
        prob.Unpack(x, &coef, &att);
        break;
      }
      solve(n, true);
      if (!score_growth || round >= kNumParams) break;

      // Score test of one more power for every free parameter below the
      // highest order: with the current solution (residual r orthogonal to
      // the current Jacobian J), adding column a lowers chi2 by
      // (a^T r)^2 / (a^T a - a^T J inv(J^T J) J^T a) to first order. A
      // power is added when that exceeds grow_threshold; all such powers at
      // once, then re-solve.
      std::array<int, kNumParams> grown = n;
      std::vector<int> candidates;
      for (int j = 0; j < kNumParams; ++j) {
        if (n[j] > 0 && n[j] < max_coeffs) {
          grown[j] = n[j] + 1;
          candidates.push_back(j);
        }
      }
      if (candidates.empty()) break;
      SensorProblem ext = prob;
      ext.SetLayout(grown);
      Eigen::VectorXd r;
      Eigen::SparseMatrix<double> jac_ext;
      if (!ext.Linearize(ext.Pack(coef, att), &r, &jac_ext)) break;
      std::vector<int> keep_cols, cand_cols;
      for (int c = 0; c < ext.NumParams(); ++c) {
        bool is_cand = false;
        for (int j : candidates) is_cand = is_cand || c == ext.col[j] + grown[j] - 1;
        (is_cand ? cand_cols : keep_cols).push_back(c);
      }
      const std::vector<double> scores = ScoreTests(jac_ext, keep_cols, cand_cols, r);
      bool added = false;
      for (size_t k = 0; k < candidates.size(); ++k) {
        if (scores[k] > options.grow_threshold) {
          ++n[candidates[k]];
          added = true;
        }
      }
      if (!added) break;
    }
    for (int j = 0; j < kNumParams; ++j) {
      if (n[j] > start_n[j]) ++ss.order_increases;
      if (n[j] < start_n[j]) ++ss.order_decreases;
    }
    ss.residuals = 3 * static_cast<int>(prob.obs.size());
    ss.coefficients = prob.num_coeffs;
    ss.nuisance = prob.num_nuisance;
    {
      std::vector<int> rows, cols;
      prob.Pattern(&rows, &cols);
      ss.jacobian_nonzeros = static_cast<int>(rows.size());
    }
    ss.solve_seconds = Seconds(ts);

    // Covariance: coefficient block of inv(J^T J), by CHOLMOD.
    const auto tc = Clock::now();
    Eigen::VectorXd r;
    Eigen::SparseMatrix<double> jac;
    if (!prob.Linearize(x, &r, &jac)) {
      throw Error(ErrorKind::kNumerical,
                  std::string(SensorName(sensor)) + ": non-finite residuals at the solution");
    }
    const double chi2 = r.squaredNorm();
    ss.chi2 = chi2;
    Eigen::MatrixXd cov_x;
    try {
      cov_x =
          averaged_cov ? *averaged_cov : CoefficientCovarianceFromJacobian(jac, prob.num_coeffs);
    } catch (const Error& e) {
      throw Error(e.kind(), std::string(SensorName(sensor)) + ": " + e.message(), e.hint());
    }
    const int dof = ss.residuals - prob.NumParams();
    // The chi2/dof inflation counts an averaged model's coefficients as the
    // weighted mean size of the models averaged (its effective number of
    // parameters; the stored coefficients of tiny weight fit little).
    if (!averaged_cov) ss.effective_coefficients = prob.num_coeffs;
    const double dof_eff = ss.residuals - prob.num_nuisance - ss.effective_coefficients;
    double scale = 1;
    if (options.inflate_by_chi2 && dof_eff > 0 && chi2 > dof_eff) scale = chi2 / dof_eff;
    Eigen::VectorXd unscale(prob.num_coeffs);
    for (int j = 0; j < kNumParams; ++j) {
      for (int k = 0; k < prob.ncoef[j]; ++k) unscale[prob.col[j] + k] = std::pow(prob.span, -k);
    }
    Eigen::MatrixXd cov_c = scale * unscale.asDiagonal() * cov_x * unscale.asDiagonal();
    // Between-plateau excess: the part of the start's (two-stage) covariance
    // that its chi2/dof inflation added, C_ij (1 - 1/sqrt(f_i f_j)). It is
    // the scatter of the per-plateau estimates about each polynomial beyond
    // their error bars (hysteresis, or an order the joint did not raise): an
    // absolute error of the curve that the pose-level information of the
    // joint problem cannot see, so it is added, not scaled. Only for
    // parameters whose order the joint kept.
    if (options.inflate_by_chi2) {
      const Eigen::MatrixXd start_cov = CoefficientCovariance(start, sensor);
      std::array<double, kNumParams> f;
      for (int j = 0; j < kNumParams; ++j) {
        const ParamPolynomial& sp = start.params[si][j];
        f[j] = sp.dof > 0 && sp.chi2 > sp.dof ? sp.chi2 / sp.dof : 1.0;
      }
      for (int i = 0; i < kNumParams; ++i) {
        for (int j = 0; j < kNumParams; ++j) {
          if (prob.col[i] < 0 || prob.col[j] < 0) continue;
          if (n[i] != start_n[i] || n[j] != start_n[j]) continue;
          const double excess = 1.0 - 1.0 / std::sqrt(f[i] * f[j]);
          if (excess <= 0) continue;
          cov_c.block(prob.col[i], prob.col[j], n[i], n[j]) +=
              excess * start_cov.block(start.CoeffIndex(sensor, i, 0),
                                       start.CoeffIndex(sensor, j, 0), n[i], n[j]);
        }
      }
    }
    ss.covariance_seconds = Seconds(tc);

    // Write the sensor's polynomials.
    for (int j = 0; j < kNumParams; ++j) {
      ParamPolynomial& p = out.params[si][j];
      if (prob.col[j] < 0) {
        p = prob.fixed[j];
        if (!p.covariance.size()) p.covariance = Eigen::MatrixXd::Zero(1, 1);
        continue;
      }
      p.order = n[j] - 1;
      p.coeffs.resize(static_cast<size_t>(n[j]));
      for (int k = 0; k < n[j]; ++k) {
        p.coeffs[static_cast<size_t>(k)] =
            coef[j][static_cast<size_t>(k)] * unscale[prob.col[j] + k];
      }
      p.covariance = cov_c.block(prob.col[j], prob.col[j], n[j], n[j]);
      if (n[j] != start_n[j]) {
        // The two-stage regression statistics are of another order.
        p.loo_rms = 0;
        p.chi2 = 0;
        p.dof = 0;
      }
    }
    // Full coefficient covariance in the model's ordering. Held parameters
    // keep their start covariance (blocks among themselves), uncorrelated
    // with the refined ones.
    const int total = out.NumCoeffs(sensor);
    Eigen::MatrixXd full = Eigen::MatrixXd::Zero(total, total);
    const bool start_full = start.coeff_covariance[si].rows() == start.NumCoeffs(sensor);
    for (int i = 0; i < kNumParams; ++i) {
      for (int j = 0; j < kNumParams; ++j) {
        const int ri = out.CoeffIndex(sensor, i, 0), rj = out.CoeffIndex(sensor, j, 0);
        const int ni = static_cast<int>(out.params[si][i].coeffs.size());
        const int nj = static_cast<int>(out.params[si][j].coeffs.size());
        if (prob.col[i] >= 0 && prob.col[j] >= 0) {
          full.block(ri, rj, ni, nj) = cov_c.block(prob.col[i], prob.col[j], ni, nj);
        } else if (prob.col[i] < 0 && prob.col[j] < 0) {
          const bool gauge_i = attitudes && std::count(gauge_index.begin(), gauge_index.end(), i);
          const bool gauge_j = attitudes && std::count(gauge_index.begin(), gauge_index.end(), j);
          if (gauge_i || gauge_j) continue;
          if (start_full) {
            full.block(ri, rj, ni, nj) = start.coeff_covariance[si].block(
                start.CoeffIndex(sensor, i, 0), start.CoeffIndex(sensor, j, 0), ni, nj);
          } else if (i == j) {
            full.block(ri, rj, ni, nj) = out.params[si][i].covariance;
          }
        }
      }
    }
    out.coeff_covariance[si] = full;

    JointSensorReport& rep = report.sensor[si];
    rep.status = ss.status;
    rep.converged = true;
    rep.iterations = ss.iterations;
    rep.initial_chi2 = ss.initial_chi2;
    rep.chi2 = ss.chi2;
    rep.residuals = ss.residuals;
    rep.coefficients = ss.coefficients;
    rep.nuisance = ss.nuisance;
    rep.dof = dof;
    rep.covariance_scale = scale;
    rep.selection = selection_name;
    report.poses = std::max(report.poses, ss.poses);
  }
  out.joint = report;
  sum.seconds = Seconds(t0);
  return out;
}

}  // namespace chambercal
