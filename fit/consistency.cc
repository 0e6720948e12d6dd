#include "fit/consistency.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/statistics.h"
#include "fit/fit_util.h"

namespace chambercal {
namespace {

using fit_internal::Floored;
using fit_internal::PooledCovariance;
using fit_internal::Whitener;

// The covariance of each pose mean as FitStaticSensor forms it.
std::vector<Eigen::Matrix3d> MeanCovariances(const StaticFitOptions& options,
                                             const std::vector<PoseObservation>& poses) {
  std::vector<Eigen::Matrix3d> covs;
  std::vector<long long> ns;
  for (const PoseObservation& p : poses) {
    covs.push_back(p.sample_cov);
    ns.push_back(p.n_samples);
  }
  const Eigen::Matrix3d pooled = Floored(PooledCovariance(covs, ns), options.variance_floor);
  std::vector<Eigen::Matrix3d> out;
  for (const PoseObservation& p : poses) {
    const Eigen::Matrix3d sample = options.weighting == StaticFitOptions::Weighting::kPooled
                                       ? pooled
                                       : Floored(p.sample_cov, options.variance_floor);
    out.push_back(sample / static_cast<double>(std::max<long long>(1, p.n_samples)));
  }
  return out;
}

// Whitened residual e = W (y - f(theta)) and Jacobian A = W df/dtheta of a pose.
struct WhitenedPose {
  Eigen::Vector3d e;
  Eigen::Matrix<double, 3, Eigen::Dynamic> a;
};

std::vector<WhitenedPose> Whiten(const StaticFitOptions& options,
                                 const std::vector<PoseObservation>& poses,
                                 const ParamVector& params, bool with_lever_arm,
                                 bool with_g_sensitivity) {
  const SensorParams est = SensorParams::FromVector(params);
  const std::vector<Eigen::Matrix3d> mean_cov = MeanCovariances(options, poses);
  std::vector<WhitenedPose> out(poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    const Eigen::Matrix3d w = Whitener(mean_cov[i]);
    out[i].e = w * (poses[i].mean - est.Predict(poses[i].s_true_si));
    out[i].a = w * PoseJacobian(est, poses[i], with_lever_arm, with_g_sensitivity);
  }
  return out;
}

}  // namespace

std::vector<PoseDiscrepancy> PoseDiscrepancies(const StaticFitOptions& options,
                                               const std::vector<PoseObservation>& poses,
                                               const ParamVector& params, bool with_lever_arm,
                                               bool with_g_sensitivity) {
  const std::vector<WhitenedPose> w =
      Whiten(options, poses, params, with_lever_arm, with_g_sensitivity);
  const int n = FittedParamCount(with_lever_arm, with_g_sensitivity);
  Eigen::MatrixXd fisher = Eigen::MatrixXd::Zero(n, n);
  for (size_t i = 0; i < poses.size(); ++i) {
    if (poses[i].train) fisher += w[i].a.transpose() * w[i].a;
  }
  const Eigen::MatrixXd cov = fisher.ldlt().solve(Eigen::MatrixXd::Identity(n, n));
  std::vector<PoseDiscrepancy> out;
  for (size_t i = 0; i < poses.size(); ++i) {
    const Eigen::Matrix3d h = w[i].a * cov * w[i].a.transpose();
    const double sign = poses[i].train ? -1.0 : 1.0;
    const Eigen::Matrix3d m = Eigen::Matrix3d::Identity() + sign * h;
    PoseDiscrepancy d;
    d.pose = poses[i].pose;
    d.train = poses[i].train;
    d.t2 = std::max(0.0, w[i].e.dot(m.ldlt().solve(w[i].e)));
    d.p_value = ChiSquareUpperTail(d.t2, 3);
    out.push_back(d);
  }
  return out;
}

void CheckConsistency(const ConsistencyOptions& options, const StaticFitOptions& estimator,
                      const std::vector<PoseObservation>& poses, SensorFit* fit) {
  if (!options.enabled || !fit->converged || fit->dof < 1) return;
  // Unit weights: a robust loss must not hide the poses that make the fit
  // inconsistent.
  double chi2 = 0;
  const bool with_lever = fit->lever_arm.use == LeverArmUse::kEstimated;
  const bool with_gs = fit->g_sensitivity.use == GSensitivityUse::kEstimated;
  const std::vector<WhitenedPose> w = Whiten(estimator, poses, fit->params, with_lever, with_gs);
  for (size_t i = 0; i < poses.size(); ++i) {
    if (poses[i].train) chi2 += w[i].e.squaredNorm();
  }
  fit->chi2 = chi2;
  fit->p_value = ChiSquareUpperTail(chi2, fit->dof);
  std::vector<PoseDiscrepancy> d =
      PoseDiscrepancies(estimator, poses, fit->params, with_lever, with_gs);
  std::stable_sort(d.begin(), d.end(), [](const PoseDiscrepancy& x, const PoseDiscrepancy& y) {
    return x.t2 > y.t2;
  });
  d.resize(std::min<size_t>(d.size(), static_cast<size_t>(std::max(0, options.worst_poses))));
  fit->worst_poses = std::move(d);
  if (fit->p_value < options.p_threshold) fit->status = kStatusInconsistent;
}

}  // namespace chambercal
