#include "fit/reference_free.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "fit/fit_util.h"
#include "fit/reference_free_internal.h"
#include "fit/robust_loss.h"

namespace chambercal {

using namespace fit_internal;

const std::vector<int>& AccelGaugeFree() {
  static const std::vector<int> kFree = {kKx, kKy,      kKz,      kBx,     kBy,
                                         kBz, kAlphaYZ, kAlphaZX, kAlphaZY};
  return kFree;
}

const char* AccelGaugeText() {
  return "alpha_xy = alpha_xz = alpha_yx = 0: the accelerometer's x axis is platform x and its y "
         "axis lies in the platform x-y plane (T upper triangular, k > 0); the rotation of the "
         "platform is not observable from the gravity norm";
}

const char* GyroGaugeText() {
  return "relative to the accelerometer's frame (see the accelerometer gauge); all 12 "
         "parameters estimated";
}

Eigen::Matrix3d AccelGaugeFromPlatform(const SensorParams& accel) {
  Eigen::Matrix3d rotation;
  UpperTriangularGauge(accel, &rotation);
  return rotation;
}

SensorParams InFrame(const SensorParams& params, const Eigen::Matrix3d& new_from_platform) {
  SensorParams out;
  if (!SensorParams::FromAffine(params.M() * new_from_platform.transpose(), params.b, &out)) {
    throw Error(ErrorKind::kInternal, "singular sensor model in InFrame");
  }
  return out;
}

namespace fit_internal {

SensorParams WithFree(const ParamVector& base, const std::vector<int>& free, const double* x) {
  ParamVector theta = base;
  for (size_t i = 0; i < free.size(); ++i) theta[free[i]] = x[i];
  return SensorParams::FromVector(theta);
}

NormTerm EvalNorm(const SensorParams& p, const Eigen::Vector3d& y) {
  NormTerm t;
  ParamJacobian c_theta;
  t.c = CorrectWithJacobian(p, y, &c_theta, &t.c_y);
  t.norm = t.c.norm();
  t.u = t.c / t.norm;
  t.dnorm_dtheta = t.u.transpose() * c_theta;
  t.dnorm_dy = t.u.transpose() * t.c_y;
  const Eigen::Matrix3d proj = (Eigen::Matrix3d::Identity() - t.u * t.u.transpose()) / t.norm;
  t.du_dy = proj * t.c_y;
  t.du_dtheta = proj * c_theta;
  return t;
}

double NormSigma(const NormTerm& t, const Eigen::Matrix3d& mean_cov) {
  return std::sqrt(std::max(1e-300, (t.dnorm_dy * mean_cov * t.dnorm_dy.transpose())(0, 0)));
}

StaticNoise NoiseAtStatics(const StaticFitOptions& estimator, const ReferenceFreeData& data,
                           int sensor) {
  StaticFitOptions o = estimator;
  o.variance_floor = data.variance_floor[sensor];
  std::vector<Eigen::Matrix3d> covs;
  std::vector<long long> ns;
  for (const auto& s : data.statics) {
    covs.push_back(s.sample_cov[sensor]);
    ns.push_back(s.n_samples);
  }
  StaticNoise noise;
  noise.pooled = Floored(PooledCovariance(covs, ns), o.variance_floor);
  noise.mean_cov.resize(covs.size());
  for (size_t k = 0; k < covs.size(); ++k) {
    noise.mean_cov[k] = MeanCovariance(o, noise.pooled, covs[k], ns[k]);
  }
  return noise;
}

}  // namespace fit_internal

ReferenceFreeResult FitReferenceFree(
    const StaticFitOptions& estimator, const ReferenceFreeOptions& options,
    const ReferenceFreeData& data, const std::array<std::optional<SensorParams>, 2>& nominal,
    const std::array<std::optional<Eigen::Matrix3d>, 2>& crb_sample_cov) {
  if (!(data.gravity_mps2 > 0)) {
    throw Error(ErrorKind::kUsage, "reference-free fit needs the local gravity", "pass --gravity");
  }
  ReferenceFreeResult result;
  AccelStage accel = FitAccel(estimator, options, data, nominal[0], crb_sample_cov[0]);
  result.start = "accel: " + accel.start + "; ";
  SensorFit gyro =
      FitGyro(estimator, options, data, accel, nominal[1], &result.solver[1], &result.start);
  result.solver[0] = accel.solver;
  for (const auto& t : accel.terms) result.up.push_back(t.u);

  // Bounds at the estimate with the CRB noise.
  std::array<Eigen::Matrix3d, 2> noise;
  for (int s = 0; s < 2; ++s) {
    if (crb_sample_cov[s]) {
      noise[s] = *crb_sample_cov[s];
    } else {
      noise[s] = NoiseAtStatics(estimator, data, s).pooled;
    }
  }
  if (!options.joint) {
    const SensorParams gyro_params = SensorParams::FromVector(gyro.params);
    result.bound = ReferenceFreeCramerRao(accel.params, gyro_params, data, result.up, noise);
    gyro.crb = result.bound.gyro;
    gyro.crb_noise = CrbNoiseSource(crb_sample_cov[1].has_value());
    FinishUncertainty(&gyro);
    result.fit[0] = std::move(accel.fit);
    result.fit[1] = std::move(gyro);
    return result;
  }

  // Joint refinement from the sequential estimate.
  const JointOutcome j = JointRefine(estimator, options, data, nominal, accel, gyro);
  // Both sensors report the joint solver; the derivative checks count the
  // sequential stages' and the joint problem's mismatches.
  for (int s = 0; s < 2; ++s) {
    const int seq_checked = result.solver[s].derivative_check_errors;
    result.solver[s] = j.solver;
    result.solver[s].derivative_check_errors += seq_checked;
  }
  result.up = j.up;
  result.start += "; joint refinement of both sensors and the gravity directions";
  result.bound = ReferenceFreeCramerRao(j.accel, j.gyro, data, result.up, noise);
  std::array<SensorFit, 2> fits = {std::move(accel.fit), std::move(gyro)};
  const std::array<SensorParams, 2> est = {j.accel, j.gyro};
  const std::array<ParamMatrix, 2> cov = {j.cov_accel, j.cov_gyro};
  const std::array<ParamMatrix, 2> crb = {result.bound.accel_joint_split,
                                          result.bound.gyro_joint_split};
  const std::array<double, 2> cost = {j.cost_accel, j.cost_gyro};
  for (int s = 0; s < 2; ++s) {
    SensorFit& fit = fits[s];
    fit.params = est[s].ToVector();
    fit.covariance = 0.5 * (cov[s] + cov[s].transpose());
    fit.crb = crb[s];
    fit.crb_noise = CrbNoiseSource(crb_sample_cov[s].has_value());
    // A sequential stage that did not converge keeps its status.
    if (fit.converged) fit.status = j.solver.Status();
    fit.converged = fit.converged && j.solver.IsSolutionUsable();
    fit.iterations += j.solver.iterations;
    fit.cost = cost[s];
  }
  UpdateJointResiduals(estimator, data, accel, j, &fits);
  for (int s = 0; s < 2; ++s) FinishUncertainty(&fits[s]);
  result.fit = std::move(fits);
  return result;
}

}  // namespace chambercal
