#include "fit/nonlinearity.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

#include "fit/fit_util.h"

namespace chambercal {
namespace {

using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;

// The normal-equation blocks of the augmented problem over the training
// poses: H = A^T A, G = A^T B, Q = B^T B, ga = A^T e, gb = B^T e; and the
// range of u per axis.
struct Blocks {
  Eigen::MatrixXd h, g;
  Eigen::Matrix3d q = Eigen::Matrix3d::Zero();
  Eigen::VectorXd ga;
  Eigen::Vector3d gb = Eigen::Vector3d::Zero();
  Eigen::Vector3d u_min = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d u_max = -u_min;
};

Blocks Accumulate(const StaticFitOptions& estimator, const std::vector<PoseObservation>& poses,
                  const SensorFit& fit) {
  using fit_internal::Floored;
  const bool with_lever = fit.lever_arm.use == LeverArmUse::kEstimated;
  const bool with_gs = fit.g_sensitivity.use == GSensitivityUse::kEstimated;
  const int n = FittedParamCount(with_lever, with_gs);
  std::vector<Eigen::Matrix3d> covs;
  std::vector<long long> ns;
  for (const PoseObservation& p : poses) {
    covs.push_back(p.sample_cov);
    ns.push_back(p.n_samples);
  }
  const Eigen::Matrix3d pooled =
      Floored(fit_internal::PooledCovariance(covs, ns), estimator.variance_floor);
  const SensorParams est = SensorParams::FromVector(fit.params);
  Blocks k;
  k.h = Eigen::MatrixXd::Zero(n, n);
  k.g = Eigen::MatrixXd::Zero(n, 3);
  k.ga = Eigen::VectorXd::Zero(n);
  for (const PoseObservation& p : poses) {
    if (!p.train) continue;
    const Eigen::Matrix3d w = fit_internal::Whitener(
        fit_internal::MeanCovariance(estimator, pooled, p.sample_cov, p.n_samples));
    const Eigen::Vector3d u = est.M() * p.s_true_si;
    const Mat3X a = w * PoseJacobian(est, p, with_lever, with_gs);
    const Eigen::Matrix3d b = w * u.cwiseAbs2().asDiagonal();
    const Eigen::Vector3d e = w * (p.mean - est.Predict(p.s_true_si));
    k.h += a.transpose() * a;
    k.g += a.transpose() * b;
    k.q += b.transpose() * b;
    k.ga += a.transpose() * e;
    k.gb += b.transpose() * e;
    k.u_min = k.u_min.cwiseMin(u);
    k.u_max = k.u_max.cwiseMax(u);
  }
  return k;
}

}  // namespace

std::optional<NonlinearityFit> CheckNonlinearity(const NonlinearityOptions& options,
                                                 const StaticFitOptions& estimator,
                                                 const std::vector<PoseObservation>& poses,
                                                 const SensorFit& fit) {
  if (!fit.converged) return std::nullopt;
  const Blocks k = Accumulate(estimator, poses, fit);
  if (!(k.q.diagonal().array() > 0).all()) return std::nullopt;
  const Eigen::LDLT<Eigen::MatrixXd> h(k.h);
  const Eigen::Matrix3d s = k.q - k.g.transpose() * h.solve(k.g);
  const Eigen::Vector3d scale = k.q.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::Matrix3d scaled = scale.asDiagonal() * s * scale.asDiagonal();
  const double ev_min = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scaled).eigenvalues()[0];
  if (!(ev_min > options.observability_threshold)) return std::nullopt;
  const Eigen::Matrix3d cov = s.inverse();
  const Eigen::Vector3d c = cov * (k.gb - k.g.transpose() * h.solve(k.ga));

  NonlinearityFit out;
  out.p_threshold = options.p_threshold;
  out.covariance = cov;
  for (int i = 0; i < 3; ++i) {
    AxisNonlinearity& a = out.axis[i];
    a.quadratic = c[i];
    a.quadratic_std = std::sqrt(std::max(0.0, cov(i, i)));
    a.range = k.u_max[i] - k.u_min[i];
    a.pct = 100 * c[i] * a.range / 8;
    a.pct_std = 100 * a.quadratic_std * a.range / 8;
    a.z = a.quadratic_std > 0 ? c[i] / a.quadratic_std : 0;
    a.p_value = std::erfc(std::abs(a.z) / std::sqrt(2.0));
    a.significant = a.p_value < options.p_threshold / 3;
  }
  return out;
}

}  // namespace chambercal
