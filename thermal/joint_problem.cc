#include "thermal/joint_problem.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace chambercal::thermal_internal {
namespace {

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

}  // namespace

void SensorProblem::SetLayout(const std::array<int, kNumParams>& n) {
  num_coeffs = 0;
  for (int j = 0; j < kNumParams; ++j) {
    ncoef[j] = n[j];
    col[j] = n[j] > 0 ? num_coeffs : -1;
    num_coeffs += n[j];
  }
  g_first = num_coeffs;
  for (int e = 0; e < kNumGSensitivity; ++e) {
    g_col[e] = g_ncoef[e] > 0 ? num_coeffs : -1;
    num_coeffs += g_ncoef[e];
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

std::vector<double> SensorProblem::Pack(const std::array<std::vector<double>, kNumParams>& c,
                                        const std::vector<double>& att,
                                        const GCoeffs& g) const {
  std::vector<double> x(static_cast<size_t>(NumParams()), 0.0);
  for (int j = 0; j < kNumParams; ++j) {
    for (int k = 0; k < ncoef[j] && k < static_cast<int>(c[j].size()); ++k) {
      x[static_cast<size_t>(col[j] + k)] = c[j][static_cast<size_t>(k)];
    }
  }
  for (int e = 0; e < kNumGSensitivity; ++e) {
    for (int k = 0; k < g_ncoef[e] && k < static_cast<int>(g[e].size()); ++k) {
      x[static_cast<size_t>(g_col[e] + k)] = g[e][static_cast<size_t>(k)];
    }
  }
  std::copy(att.begin(), att.end(), x.begin() + num_coeffs);
  return x;
}

void SensorProblem::Unpack(const std::vector<double>& x,
                           std::array<std::vector<double>, kNumParams>* c,
                           std::vector<double>* att, GCoeffs* g) const {
  for (int j = 0; j < kNumParams; ++j) {
    (*c)[j].assign(x.begin() + std::max(col[j], 0), x.begin() + std::max(col[j], 0) + ncoef[j]);
  }
  for (int e = 0; e < kNumGSensitivity && g; ++e) {
    (*g)[e].assign(x.begin() + std::max(g_col[e], 0),
                   x.begin() + std::max(g_col[e], 0) + g_ncoef[e]);
  }
  att->assign(x.begin() + num_coeffs, x.end());
}

LeastSquaresProblem SensorProblem::Problem() const {
  LeastSquaresProblem ls;
  ls.num_params = NumParams();
  ls.num_residuals = 3 * static_cast<int>(obs.size());
  Pattern(&ls.jac_rows, &ls.jac_cols);
  ls.evaluate = [this](const double* xx, double* r, double* jac) { return Evaluate(xx, r, jac); };
  return ls;
}

bool SensorProblem::Linearize(const std::vector<double>& x, Eigen::VectorXd* r,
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

ParamVector SensorProblem::Theta(const double* x, double dt) const {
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

Eigen::Matrix3d SensorProblem::GSensitivity(const double* x, double dt) const {
  Eigen::Matrix3d k_g = Eigen::Matrix3d::Zero();
  const double u = dt / span;
  for (int e = 0; e < kNumGSensitivity; ++e) {
    double v = 0;
    for (int k = g_ncoef[e]; k-- > 0;) v = v * u + x[g_col[e] + k];
    k_g(e / 3, e % 3) = v;
  }
  return k_g;
}

void SensorProblem::Pattern(std::vector<int>* rows, std::vector<int>* cols) const {
  for (size_t i = 0; i < obs.size(); ++i) {
    for (int a = 0; a < 3; ++a) {
      const int r = static_cast<int>(3 * i) + a;
      for (int j : row_params[a]) {
        for (int k = 0; k < ncoef[j]; ++k) {
          rows->push_back(r);
          cols->push_back(col[j] + k);
        }
      }
      // K_g entry (b, c) enters raw row b (whitened rows >= b).
      for (int e = 0; e < 3 * (a + 1); ++e) {
        for (int k = 0; k < g_ncoef[e]; ++k) {
          rows->push_back(r);
          cols->push_back(g_col[e] + k);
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

bool SensorProblem::Evaluate(const double* x, double* r, double* jac) const {
  double* jv = jac;
  for (size_t i = 0; i < obs.size(); ++i) {
    const Observation& o = obs[i];
    const SensorParams p = SensorParams::FromVector(Theta(x, o.dt));
    Eigen::Vector3d s = o.s;
    Eigen::Matrix<double, 3, 2> j_dir;
    if (o.attitude) s = gravity * Direction(o, x + o.attitude_col, jac ? &j_dir : nullptr);
    ParamJacobian j_theta;
    Eigen::Matrix3d j_true;
    const Eigen::Vector3d pred = p.Predict(s, jac ? &j_theta : nullptr, jac ? &j_true : nullptr) +
                                 GSensitivity(x, o.dt) * o.f;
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
      for (int e = 0; e < 3 * (a + 1); ++e) {
        double pw = 1;
        const double d = -o.w(a, e / 3) * o.f[e % 3];
        for (int k = 0; k < g_ncoef[e]; ++k, pw *= u) *jv++ = d * pw;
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

}  // namespace chambercal::thermal_internal
