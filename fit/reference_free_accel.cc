// The reference-free accelerometer stage (see fit/reference_free.h): check
// the poses, start from the ellipsoid fit, solve the IRLS passes over the
// weighted gravity norms, then the covariance and the residuals.
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "fit/fit_util.h"
#include "fit/reference_free.h"
#include "fit/reference_free_internal.h"
#include "fit/robust_loss.h"

namespace chambercal::fit_internal {
namespace {

// Closed-form start: algebraic quadric through the means, scaled so that it
// is the sphere of radius g after calibration. Returns false when the
// quadric is not an ellipsoid (too few or degenerate poses).
bool EllipsoidStart(const std::vector<Eigen::Vector3d>& means, double g, SensorParams* out) {
  const auto n = static_cast<Eigen::Index>(means.size());
  if (n < 9) return false;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  for (const auto& m : means) center += m;
  center /= static_cast<double>(n);
  double spread = 0;
  for (const auto& m : means) spread += (m - center).squaredNorm();
  spread = std::sqrt(spread / static_cast<double>(n));
  if (!(spread > 0)) return false;
  Eigen::MatrixXd d(n, 10);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d p = (means[static_cast<size_t>(i)] - center) / spread;
    d.row(i) << p[0] * p[0], p[1] * p[1], p[2] * p[2], 2 * p[0] * p[1], 2 * p[0] * p[2],
        2 * p[1] * p[2], p[0], p[1], p[2], 1.0;
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(d, Eigen::ComputeFullV);
  Eigen::Matrix<double, 10, 1> v = svd.matrixV().col(9);
  Eigen::Matrix3d a;
  a << v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2];
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(a);
  if (eig.eigenvalues()[2] < 0) {
    a = -a;
    v = -v;
  } else if (eig.eigenvalues()[0] <= 0) {
    return false;
  }
  if (Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(a).eigenvalues()[0] <= 0) return false;
  const Eigen::Vector3d c = -0.5 * a.inverse() * v.segment<3>(6);
  const double gamma = c.dot(a * c) - v[9];
  if (!(gamma > 0)) return false;
  const Eigen::Matrix3d a_y = (g * g / (gamma * spread * spread)) * a;  // inv(M)^T inv(M)
  Eigen::LLT<Eigen::Matrix3d> llt(a_y);
  if (llt.info() != Eigen::Success) return false;
  const Eigen::Matrix3d upper = llt.matrixL().transpose();  // inv(M), upper triangular
  SensorParams p;
  if (!SensorParams::FromAffine(upper.inverse(), center + spread * c, &p)) return false;
  for (int i : kAccelGaugeFixed) p.alpha[i - kAlphaXY] = 0;
  *out = p;
  return true;
}

// Fisher information of the weighted norm residuals over the 9 free
// parameters.
Eigen::MatrixXd NormFisher(const SensorParams& p, const ReferenceFreeData& data,
                           const std::vector<Eigen::Matrix3d>& mean_cov,
                           const std::vector<double>& weight) {
  const auto& free = AccelGaugeFree();
  Eigen::MatrixXd f = Eigen::MatrixXd::Zero(kNumAccelFree, kNumAccelFree);
  for (size_t k = 0; k < data.statics.size(); ++k) {
    if (!data.statics[k].train || weight[k] <= 0) continue;
    const NormTerm t = EvalNorm(p, data.statics[k].mean[0]);
    const double sigma = NormSigma(t, mean_cov[k]);
    Eigen::VectorXd j(kNumAccelFree);
    for (int i = 0; i < kNumAccelFree; ++i)
      j[i] = t.dnorm_dtheta[free[static_cast<size_t>(i)]] / sigma;
    f += weight[k] * j * j.transpose();
  }
  return f;
}

void CheckAccelPoses(const ReferenceFreeData& data, const StaticFitOptions& estimator,
                     const ReferenceFreeOptions& options,
                     const std::optional<SensorParams>& nominal) {
  std::vector<Eigen::Vector3d> means;
  for (const auto& s : data.statics) {
    if (s.train) means.push_back(s.mean[0]);
  }
  const int n = static_cast<int>(means.size());
  if (n < std::max(9, options.min_static_poses)) {
    throw Error(ErrorKind::kNumerical,
                "accel: " + std::to_string(n) +
                    " training static poses cannot determine the 9 reference-free parameters "
                    "(k_x, k_y, k_z, b_x, b_y, b_z, alpha_yz, alpha_zx, alpha_zy)",
                "record at least " + std::to_string(std::max(9, options.min_static_poses)) +
                    " static poses in different orientations (12 or more recommended), or train "
                    "on all of them (--split all)");
  }
  // The means of poses whose up vectors lie in one plane (a great or small
  // circle) lie in one plane of the output space: the sphere is then not
  // determined along its normal.
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  for (const auto& m : means) center += m;
  center /= n;
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& m : means) scatter += (m - center) * (m - center).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  const Eigen::Vector3d normal = eig.eigenvectors().col(0);
  // Noise of the means along the normal (pooled sample covariance / samples).
  double n_mean = 0;
  for (const auto& s : data.statics) {
    n_mean += static_cast<double>(std::max<long long>(1, s.n_samples));
  }
  n_mean /= std::max<size_t>(1, data.statics.size());
  const Eigen::Matrix3d pooled = NoiseAtStatics(estimator, data, 0).pooled;
  const double noise_var = normal.dot(pooled * normal) / n_mean;
  const double out_of_plane_var = eig.eigenvalues()[0] / n;
  if (eig.eigenvalues()[0] > estimator.observability_threshold * eig.eigenvalues()[2] &&
      out_of_plane_var >
          options.min_out_of_plane_sigma * options.min_out_of_plane_sigma * noise_var) {
    return;
  }
  // Name the parameters from the Fisher information at a plausible model.
  SensorParams guess;
  if (nominal) {
    guess = *nominal;
  } else {
    guess.k = Eigen::Vector3d::Constant(std::sqrt(eig.eigenvalues()[2] / n) / data.gravity_mps2);
    guess.b = center;
  }
  std::vector<Eigen::Matrix3d> cov(data.statics.size(), Eigen::Matrix3d::Identity());
  std::vector<double> w(data.statics.size(), 1.0);
  // The poses are planar within their noise, so the Fisher information is
  // nearly (not exactly) singular: name its weak directions.
  std::string names = UndeterminedParams(NormFisher(guess, data, cov, w), AccelGaugeFree(),
                                         std::max(estimator.observability_threshold, 1e-4));
  if (names.empty()) names = "the parameters along that normal";
  throw Error(ErrorKind::kNumerical,
              "accel: the training static poses' gravity directions lie in one plane (normal " +
                  DirectionText(normal) + " in sensor axes), so " + names + " are not determined",
              "add static poses whose up vector has a component along " + DirectionText(normal));
}

// Start point: the ellipsoid fit when it lies within the sensitivity
// bounds, else the nominal model.
SensorParams AccelStart(const StaticFitOptions& o, const ReferenceFreeData& data,
                        const std::optional<SensorParams>& nominal, std::string* start_text) {
  std::vector<Eigen::Vector3d> train_means;
  for (const auto& s : data.statics) {
    if (s.train) train_means.push_back(s.mean[0]);
  }
  SensorParams start;
  bool have_start = EllipsoidStart(train_means, data.gravity_mps2, &start);
  if (have_start && nominal) {
    for (int i = 0; i < 3; ++i) {
      if (std::abs(start.k[i] - nominal->k[i]) >
          o.sensitivity_bound_fraction * std::abs(nominal->k[i])) {
        have_start = false;  // outside the bounds: an outlier pose or a bad profile
      }
    }
  }
  if (have_start) {
    *start_text = "ellipsoid fit";
  } else if (nominal) {
    start = *nominal;
    for (int i : kAccelGaugeFixed) start.alpha[i - kAlphaXY] = 0;
    *start_text = "nominal";
  } else {
    throw Error(ErrorKind::kNumerical,
                "accel: the static poses' means do not lie on an ellipsoid, and no nominal "
                "model was given to start from",
                "pass the sensor profile (--profile) or check the static intervals");
  }
  return start;
}

// The IRLS passes over the weighted norm residuals of the training statics
// `train` from theta; noise weights (sigma_k) re-evaluated at every pass.
// Returns the passes run; st->solver holds the last solve with the total
// iterations.
int SolveAccel(const StaticFitOptions& o, const ReferenceFreeOptions& options,
               const ReferenceFreeData& data, const std::optional<SensorParams>& nominal,
               const std::vector<size_t>& train, ParamVector* theta, std::vector<double>* weight,
               AccelStage* st) {
  const double g = data.gravity_mps2;
  const auto& free = AccelGaugeFree();
  const size_t n_static = data.statics.size();
  std::vector<double> sigma(n_static, 1.0);
  LeastSquaresProblem problem;
  problem.num_params = kNumAccelFree;
  problem.num_residuals = static_cast<int>(train.size());
  for (int r = 0; r < problem.num_residuals; ++r) {
    for (int c = 0; c < kNumAccelFree; ++c) {
      problem.jac_rows.push_back(r);
      problem.jac_cols.push_back(c);
    }
  }
  int passes = 0, total_iterations = 0;
  const int max_passes = IrlsPasses(o.robust, options.reweight_passes);
  for (int pass = 0; pass < max_passes; ++pass) {
    const SensorParams cur = SensorParams::FromVector(*theta);
    for (size_t k = 0; k < n_static; ++k) {
      sigma[k] = NormSigma(EvalNorm(cur, data.statics[k].mean[0]), st->mean_cov[k]);
    }
    std::vector<double> x(kNumAccelFree);
    for (int i = 0; i < kNumAccelFree; ++i) x[i] = (*theta)[free[static_cast<size_t>(i)]];
    SetBounds(free, nominal, o, options.bias_bound_si[0], &problem, &x);
    const ParamVector base = *theta;
    problem.evaluate = [&](const double* px, double* r, double* jac) {
      const SensorParams p = WithFree(base, free, px);
      for (size_t i = 0; i < train.size(); ++i) {
        const size_t k = train[i];
        const NormTerm t = EvalNorm(p, data.statics[k].mean[0]);
        const double s = std::sqrt((*weight)[k]) / sigma[k];
        r[i] = s * (t.norm - g);
        if (jac) {
          for (int c = 0; c < kNumAccelFree; ++c) {
            jac[i * kNumAccelFree + c] = s * t.dnorm_dtheta[free[static_cast<size_t>(c)]];
          }
        }
      }
      return true;
    };
    SolverOptions so = o.solver;
    so.start_is_near_optimum = true;
    so.check_derivatives = o.solver.check_derivatives && pass == 0;
    const int checked = st->solver.derivative_check_errors;
    st->solver = SolveLeastSquares(so, problem, &x);
    if (pass > 0) st->solver.derivative_check_errors = checked;
    total_iterations += st->solver.iterations;
    *theta = WithFree(base, free, x.data()).ToVector();
    ++passes;
    // New robust weights at the estimate.
    const SensorParams est = SensorParams::FromVector(*theta);
    std::vector<double> rho;
    for (size_t k : train) {
      const NormTerm t = EvalNorm(est, data.statics[k].mean[0]);
      rho.push_back(std::abs(t.norm - g) / NormSigma(t, st->mean_cov[k]));
    }
    const double change = Reweight(o.robust, rho, 1, train, weight);
    if (pass + 1 >= options.reweight_passes && change <= o.robust.weight_tolerance) break;
  }
  st->solver.iterations = total_iterations;
  return passes;
}

// Observability, covariance and bound at the estimate st->params, the norm
// terms, the cost and the sensitivity of the estimate to the pose means (for
// the gyroscope's covariance): d(x) = -inv(F) sum_k j_k^T dr_k.
void AccelCovariance(const StaticFitOptions& o, const ReferenceFreeData& data,
                     const std::optional<Eigen::Matrix3d>& crb_sample_cov,
                     const std::vector<double>& weight, AccelStage* st) {
  const double g = data.gravity_mps2;
  const auto& free = AccelGaugeFree();
  const size_t n_static = data.statics.size();
  const Eigen::MatrixXd fisher = NormFisher(st->params, data, st->mean_cov, weight);
  const std::string undetermined = UndeterminedParams(fisher, free, o.observability_threshold);
  if (!undetermined.empty()) {
    throw Error(
        ErrorKind::kNumerical,
        "accel: parameters " + undetermined + " are not determined by the training static poses",
        "add static poses in orientations along more directions");
  }
  const Eigen::MatrixXd cov_free = SymmetricInverse(fisher);
  SensorFit& fit = st->fit;
  fit.covariance = Embed(cov_free, free);
  // Bound: the same Fisher information with the CRB noise and unit weights.
  std::vector<Eigen::Matrix3d> crb_cov(n_static);
  const Eigen::Matrix3d crb_sample =
      crb_sample_cov ? *crb_sample_cov : NoiseAtStatics(o, data, 0).pooled;
  for (size_t k = 0; k < n_static; ++k) {
    crb_cov[k] =
        crb_sample / static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
  }
  std::vector<double> unit(n_static, 1.0);
  fit.crb = Embed(SymmetricInverse(NormFisher(st->params, data, crb_cov, unit)), free);
  fit.crb_noise = CrbNoiseSource(crb_sample_cov.has_value());

  st->terms.resize(n_static);
  st->sensitivity.assign(n_static, Eigen::Matrix<double, kNumParams, 3>::Zero());
  double cost = 0;
  for (size_t k = 0; k < n_static; ++k) {
    st->terms[k] = EvalNorm(st->params, data.statics[k].mean[0]);
    if (!data.statics[k].train) continue;
    const NormTerm& t = st->terms[k];
    const double s = std::sqrt(weight[k]) / NormSigma(t, st->mean_cov[k]);
    cost += s * s * (t.norm - g) * (t.norm - g);
    Eigen::VectorXd j(kNumAccelFree);
    for (int i = 0; i < kNumAccelFree; ++i) j[i] = s * t.dnorm_dtheta[free[static_cast<size_t>(i)]];
    const Eigen::MatrixXd d = -cov_free * j * (s * t.dnorm_dy);  // 9 x 3
    for (int i = 0; i < kNumAccelFree; ++i)
      st->sensitivity[k].row(free[static_cast<size_t>(i)]) = d.row(i);
  }
  fit.cost = cost;
}

// Per-static residuals, their RMS and outliers at the estimate (the terms
// and fit.covariance set).
void AccelResiduals(const StaticFitOptions& o, const ReferenceFreeData& data,
                    const std::vector<size_t>& train, const std::vector<double>& weight,
                    const SensorParams& raw, AccelStage* st) {
  const double g = data.gravity_mps2;
  SensorFit& fit = st->fit;
  {
    std::vector<double> rho;
    for (size_t k : train) {
      rho.push_back(std::abs(st->terms[k].norm - g) / NormSigma(st->terms[k], st->mean_cov[k]));
    }
    fit.residual_scale = ResidualScale(o.robust, rho, 1);
  }
  SplitRms rms(1);
  for (size_t k = 0; k < data.statics.size(); ++k) {
    const StaticObservation& s = data.statics[k];
    const NormTerm& t = st->terms[k];
    const Eigen::Vector3d raw_c = raw.Correct(s.mean[0]);
    PoseResidual r;
    r.pose = s.id;
    r.train = s.train;
    r.kind = "pose";
    r.unit = "mg";
    r.residual_si = t.c - g * t.u;
    r.raw_residual_si = raw_c - g * raw_c.normalized();
    r.residual = kMilliGPerMps2 * r.residual_si;
    r.raw_residual = kMilliGPerMps2 * r.raw_residual_si;
    // Test poses: the prediction's uncertainty adds to the noise.
    double var = std::pow(NormSigma(t, st->mean_cov[k]), 2);
    if (!s.train) var += (t.dnorm_dtheta * fit.covariance * t.dnorm_dtheta.transpose())(0, 0);
    r.rho = std::abs(t.norm - g) / std::sqrt(var);
    r.weight = s.train ? weight[k] : 0.0;
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * fit.residual_scale;
    if (r.outlier) fit.outliers.push_back(s.id);
    rms.Add(s.train, (t.norm - g) * (t.norm - g), (raw_c.norm() - g) * (raw_c.norm() - g));
    fit.residuals.push_back(r);
  }
  rms.SetCalibrated(kMilliGPerMps2, &fit);
  rms.SetRaw(kMilliGPerMps2, &fit);
}

}  // namespace

AccelStage FitAccel(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                    const ReferenceFreeData& data, const std::optional<SensorParams>& nominal,
                    const std::optional<Eigen::Matrix3d>& crb_sample_cov) {
  const size_t n_static = data.statics.size();
  CheckAccelPoses(data, o, options, nominal);
  AccelStage st;
  st.mean_cov = NoiseAtStatics(o, data, 0).mean_cov;
  ParamVector theta = AccelStart(o, data, nominal, &st.start).ToVector();

  std::vector<double> weight(n_static, 1.0);
  std::vector<size_t> train;
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) {
      train.push_back(k);
    } else {
      weight[k] = 0;
    }
  }
  const int passes = SolveAccel(o, options, data, nominal, train, &theta, &weight, &st);
  st.params = SensorParams::FromVector(theta);
  for (int i : kAccelGaugeFixed) st.params.alpha[i - kAlphaXY] = 0;

  AccelCovariance(o, data, crb_sample_cov, weight, &st);
  SensorFit& fit = st.fit;
  SetSolverFields(st.solver, o.robust, passes, &fit);
  fit.params = st.params.ToVector();
  fit.dof = static_cast<int>(train.size()) - kNumAccelFree;
  fit.gauge = AccelGaugeText();
  for (int i : kAccelGaugeFixed) fit.fixed_params.push_back(ParamNames()[i]);
  fit.residual_unit = "mg";
  FinishUncertainty(&fit);
  AccelResiduals(o, data, train, weight, UncalibratedModel(nominal, st.params), &st);
  return st;
}

}  // namespace chambercal::fit_internal
