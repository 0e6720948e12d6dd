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

Eigen::Matrix3d MeanCovariance(const StaticFitOptions& o, const Eigen::Matrix3d& pooled,
                               const Eigen::Matrix3d& sample_cov, long long n_samples) {
  const Eigen::Matrix3d sample = o.weighting == StaticFitOptions::Weighting::kPooled
                                     ? pooled
                                     : Floored(sample_cov, o.variance_floor);
  return sample / static_cast<double>(std::max<long long>(1, n_samples));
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

const std::vector<int>& AllParams() {
  static_assert(kNumParams == 12);
  static const std::vector<int> kAll = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
  return kAll;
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

void SetBounds(const std::vector<int>& free, const std::optional<SensorParams>& nominal,
               const StaticFitOptions& o, double bias_bound, LeastSquaresProblem* problem,
               std::vector<double>* x) {
  problem->lower.assign(free.size(), -kInfiniteBound);
  problem->upper.assign(free.size(), kInfiniteBound);
  for (size_t i = 0; i < free.size(); ++i) {
    const int p = free[i];
    if (p >= kAlphaXY) {
      problem->lower[i] = -o.max_alpha_rad;
      problem->upper[i] = o.max_alpha_rad;
    } else if (p < kBx && nominal) {
      const double k = nominal->k[p], d = o.sensitivity_bound_fraction * std::abs(k);
      problem->lower[i] = k - d;
      problem->upper[i] = k + d;
    } else if (p >= kBx && p < kAlphaXY && nominal && bias_bound > 0) {
      const double d = bias_bound * std::abs(nominal->k[p - kBx]);
      problem->lower[i] = nominal->b[p - kBx] - d;
      problem->upper[i] = nominal->b[p - kBx] + d;
    }
    (*x)[i] = std::clamp((*x)[i], problem->lower[i], problem->upper[i]);
  }
}

SensorParams UncalibratedModel(const std::optional<SensorParams>& nominal,
                               const SensorParams& estimate) {
  if (nominal) return *nominal;
  SensorParams raw;
  raw.k = Eigen::Vector3d::Constant(estimate.k.mean());
  return raw;
}

double Reweight(const RobustLossOptions& o, const std::vector<double>& rho, int components,
                const std::vector<size_t>& index, std::vector<double>* weight) {
  const double scale = ResidualScale(o, rho, components);
  double change = 0;
  for (size_t i = 0; i < index.size(); ++i) {
    const double w = RobustWeight(o, rho[i] / scale);
    change = std::max(change, std::abs(w - (*weight)[index[i]]));
    (*weight)[index[i]] = w;
  }
  return change;
}

double SplitRms::Rms(const double* sum, int split) const {
  return count_[split] ? std::sqrt(sum[split] / (components_ * count_[split])) : 0.0;
}

void SplitRms::SetCalibrated(double to_unit, SensorFit* fit) const {
  fit->rms_train_si = Rms(sum_, 0);
  fit->rms_test_si = Rms(sum_, 1);
  fit->rms_train = to_unit * fit->rms_train_si;
  fit->rms_test = to_unit * fit->rms_test_si;
}

void SplitRms::SetRaw(double to_unit, SensorFit* fit) const {
  fit->rms_raw_train_si = Rms(raw_sum_, 0);
  fit->rms_raw_test_si = Rms(raw_sum_, 1);
  fit->rms_raw_train = to_unit * fit->rms_raw_train_si;
  fit->rms_raw_test = to_unit * fit->rms_raw_test_si;
}

void SetSolverFields(const SolverSummary& solver, const RobustLossOptions& robust, int passes,
                     SensorFit* fit) {
  fit->status = solver.Status();
  fit->converged = solver.IsSolutionUsable();
  fit->iterations = solver.iterations;
  fit->robust_loss = RobustLossName(robust.type);
  fit->robust_scale_sigma =
      robust.type != RobustLossOptions::Type::kNone ? robust.scale_sigma : 0;
  fit->robust_iterations = passes;
}

void CollectOutliers(SensorFit* fit) {
  for (const PoseResidual& r : fit->residuals) {
    if (r.outlier &&
        std::find(fit->outliers.begin(), fit->outliers.end(), r.pose) == fit->outliers.end()) {
      fit->outliers.push_back(r.pose);
    }
  }
  std::sort(fit->outliers.begin(), fit->outliers.end());
}

std::string IdList(const std::vector<int>& ids) {
  std::string s;
  for (int id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

}  // namespace chambercal::fit_internal
