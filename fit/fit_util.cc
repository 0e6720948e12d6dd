#include "fit/fit_util.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <sstream>

namespace chambercal::fit_internal {

Eigen::Matrix3d PooledCovariance(const std::vector<Eigen::Matrix3d>& covs,
                                 const std::vector<long long>& n_samples) {
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  double dof = 0;
  for (size_t i = 0; i < covs.size(); ++i) {
    if (n_samples[i] < 2) continue;
    sum += static_cast<double>(n_samples[i] - 1) * covs[i];
    dof += static_cast<double>(n_samples[i] - 1);
  }
  return dof > 0 ? Eigen::Matrix3d(sum / dof) : Eigen::Matrix3d::Identity();
}

Eigen::Matrix3d Floored(Eigen::Matrix3d c, double floor) {
  for (int i = 0; i < 3; ++i) c(i, i) = std::max(c(i, i), floor);
  return c;
}

Eigen::Matrix3d Whitener(const Eigen::Matrix3d& cov) {
  Eigen::LLT<Eigen::Matrix3d> llt(cov);
  if (llt.info() != Eigen::Success) {
    return cov.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal();
  }
  return llt.matrixL().solve(Eigen::Matrix3d::Identity());
}

Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& u) {
  Eigen::Index axis;
  u.cwiseAbs().minCoeff(&axis);
  const Eigen::Vector3d b1 = u.cross(Eigen::Vector3d::Unit(axis)).normalized();
  Eigen::Matrix<double, 3, 2> b;
  b.col(0) = b1;
  b.col(1) = u.cross(b1);
  return b;
}

std::string DirectionText(const Eigen::Vector3d& v_in) {
  // These are axes and plane normals: the sign is arbitrary, so the largest
  // component is made positive, and an axis-aligned direction is named.
  Eigen::Index k = 0;
  const double norm = v_in.norm();
  v_in.cwiseAbs().maxCoeff(&k);
  const Eigen::Vector3d v = v_in[k] < 0 ? Eigen::Vector3d(-v_in) : v_in;
  if (norm > 0 && v[k] / norm > 0.9995) return std::string("+") + "xyz"[k];
  std::ostringstream s;
  s.precision(2);
  s << std::fixed << "(" << v[0] << ", " << v[1] << ", " << v[2] << ")";
  return s.str();
}

std::string UndeterminedParams(const Eigen::MatrixXd& fisher, const std::vector<int>& index,
                               double threshold) {
  const Eigen::Index n = fisher.rows();
  const Eigen::VectorXd d = fisher.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(d.asDiagonal() * fisher * d.asDiagonal());
  const double top = eig.eigenvalues()[n - 1];
  Eigen::VectorXd weight = Eigen::VectorXd::Zero(n);
  bool any = false;
  for (Eigen::Index e = 0; e < n; ++e) {
    if (eig.eigenvalues()[e] >= threshold * top) break;
    weight += eig.eigenvectors().col(e).cwiseAbs2();
    any = true;
  }
  // A parameter with zero information has a zero diagonal and is scaled to
  // 1e150 above; its eigenvector is then a unit vector and is caught too.
  std::string names;
  if (!any) return names;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (weight[i] > 0.05) {
      names +=
          (names.empty() ? "" : ", ") + std::string(ParamNames()[index[static_cast<size_t>(i)]]);
    }
  }
  return names;
}

Eigen::MatrixXd SymmetricInverse(const Eigen::MatrixXd& m) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (m + m.transpose()));
  const double top = eig.eigenvalues().cwiseAbs().maxCoeff();
  Eigen::VectorXd inv(m.rows());
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    const double l = eig.eigenvalues()[i];
    inv[i] = l > 1e-15 * top ? 1.0 / l : 0.0;
  }
  return eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose();
}

ParamMatrix Embed(const Eigen::MatrixXd& m, const std::vector<int>& index) {
  ParamMatrix out = ParamMatrix::Zero();
  for (size_t r = 0; r < index.size(); ++r) {
    for (size_t c = 0; c < index.size(); ++c) {
      out(index[r], index[c]) = m(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c));
    }
  }
  return out;
}

void FinishUncertainty(SensorFit* fit) {
  const ParamVector sd = fit->covariance.diagonal().cwiseMax(0).cwiseSqrt();
  fit->correlation.setZero();
  for (int r = 0; r < kNumParams; ++r) {
    for (int c = 0; c < kNumParams; ++c) {
      if (sd[r] > 0 && sd[c] > 0) fit->correlation(r, c) = fit->covariance(r, c) / (sd[r] * sd[c]);
    }
    const double crb = fit->crb(r, r);
    fit->std_over_crb[r] = crb > 0 ? sd[r] / std::sqrt(crb) : 0.0;
  }
}

std::string IdList(const std::vector<int>& ids) {
  std::string s;
  for (int id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

}  // namespace chambercal::fit_internal
