#include "fit/reference_free.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "fit/fit_util.h"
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

namespace {

constexpr int kNumAccelFree = 9;

SensorParams WithFree(const ParamVector& base, const std::vector<int>& free, const double* x) {
  ParamVector theta = base;
  for (size_t i = 0; i < free.size(); ++i) theta[free[i]] = x[i];
  return SensorParams::FromVector(theta);
}

// |c|, u = c / |c| and their derivatives for c = T inv(K) (y - b).
struct NormTerm {
  Eigen::Vector3d c, u;
  double norm = 0;
  Eigen::Matrix<double, 1, kNumParams> dnorm_dtheta;
  Eigen::RowVector3d dnorm_dy;
  Eigen::Matrix3d du_dy;
  ParamJacobian du_dtheta;
  Eigen::Matrix3d c_y;  // dc/dy
};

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

// Standard deviation of |c| for Cov(y) = mean_cov.
double NormSigma(const NormTerm& t, const Eigen::Matrix3d& mean_cov) {
  return std::sqrt(std::max(1e-300, (t.dnorm_dy * mean_cov * t.dnorm_dy.transpose())(0, 0)));
}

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

// Bounds of a problem over `free` parameters.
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

// One sensor's noise at the statics (0 accelerometer, 1 gyroscope): the
// per-sample covariance pooled over them (floored), and each static mean's
// covariance, the pooled or the static's own floored sample covariance (by
// o.weighting) over its sample count.
struct StaticNoise {
  Eigen::Matrix3d pooled;
  std::vector<Eigen::Matrix3d> mean_cov;
};
StaticNoise NoiseAtStatics(const StaticFitOptions& o, const ReferenceFreeData& data, int sensor) {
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
    const Eigen::Matrix3d sample = o.weighting == StaticFitOptions::Weighting::kPooled
                                       ? noise.pooled
                                       : Floored(covs[k], o.variance_floor);
    noise.mean_cov[k] = sample / static_cast<double>(std::max<long long>(1, ns[k]));
  }
  return noise;
}

// ------------------------------------------------------------ accelerometer
struct AccelStage {
  SensorParams params;
  SensorFit fit;
  SolverSummary solver;
  std::vector<NormTerm> terms;            // per static, at the estimate
  std::vector<Eigen::Matrix3d> mean_cov;  // Cov(y_k) used for the weights
  // d(theta)/d(y_k) of the estimate (12 x 3 per static; zero for test statics).
  std::vector<Eigen::Matrix<double, kNumParams, 3>> sensitivity;
  std::string start;
};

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

AccelStage FitAccel(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                    const ReferenceFreeData& data, const std::optional<SensorParams>& nominal,
                    const std::optional<Eigen::Matrix3d>& crb_sample_cov) {
  const double g = data.gravity_mps2;
  const auto& free = AccelGaugeFree();
  const size_t n_static = data.statics.size();
  CheckAccelPoses(data, o, options, nominal);

  StaticNoise noise = NoiseAtStatics(o, data, 0);
  const Eigen::Matrix3d pooled = noise.pooled;
  AccelStage st;
  st.mean_cov = std::move(noise.mean_cov);

  // Start point.
  std::vector<Eigen::Vector3d> train_means;
  for (const auto& s : data.statics) {
    if (s.train) train_means.push_back(s.mean[0]);
  }
  SensorParams start;
  bool have_start = EllipsoidStart(train_means, g, &start);
  if (have_start && nominal) {
    for (int i = 0; i < 3; ++i) {
      if (std::abs(start.k[i] - nominal->k[i]) >
          o.sensitivity_bound_fraction * std::abs(nominal->k[i])) {
        have_start = false;  // outside the bounds: an outlier pose or a bad profile
      }
    }
  }
  if (have_start) {
    st.start = "ellipsoid fit";
  } else if (nominal) {
    start = *nominal;
    for (int i : kAccelGaugeFixed) start.alpha[i - kAlphaXY] = 0;
    st.start = "nominal";
  } else {
    throw Error(ErrorKind::kNumerical,
                "accel: the static poses' means do not lie on an ellipsoid, and no nominal "
                "model was given to start from",
                "pass the sensor profile (--profile) or check the static intervals");
  }

  ParamVector theta = start.ToVector();
  std::vector<double> weight(n_static, 1.0), sigma(n_static, 1.0);
  for (size_t k = 0; k < n_static; ++k) {
    if (!data.statics[k].train) weight[k] = 0;
  }
  const bool robust = o.robust.type != RobustLossOptions::Type::kNone;
  const int max_passes =
      std::max(1, robust ? std::max(o.robust.max_iterations, options.reweight_passes)
                         : options.reweight_passes);
  std::vector<size_t> train;
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) train.push_back(k);
  }

  LeastSquaresProblem problem;
  problem.num_params = kNumAccelFree;
  problem.num_residuals = static_cast<int>(train.size());
  for (int r = 0; r < problem.num_residuals; ++r) {
    for (int c = 0; c < kNumAccelFree; ++c) {
      problem.jac_rows.push_back(r);
      problem.jac_cols.push_back(c);
    }
  }
  int passes = 0;
  int total_iterations = 0;
  for (int pass = 0; pass < max_passes; ++pass) {
    const SensorParams cur = SensorParams::FromVector(theta);
    for (size_t k = 0; k < n_static; ++k) {
      sigma[k] = NormSigma(EvalNorm(cur, data.statics[k].mean[0]), st.mean_cov[k]);
    }
    std::vector<double> x(kNumAccelFree);
    for (int i = 0; i < kNumAccelFree; ++i) x[i] = theta[free[static_cast<size_t>(i)]];
    SetBounds(free, nominal, o, options.bias_bound_si[0], &problem, &x);
    const ParamVector base = theta;
    problem.evaluate = [&](const double* px, double* r, double* jac) {
      const SensorParams p = WithFree(base, free, px);
      for (size_t i = 0; i < train.size(); ++i) {
        const size_t k = train[i];
        const NormTerm t = EvalNorm(p, data.statics[k].mean[0]);
        const double s = std::sqrt(weight[k]) / sigma[k];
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
    const int checked = st.solver.derivative_check_errors;
    st.solver = SolveLeastSquares(so, problem, &x);
    if (pass > 0) st.solver.derivative_check_errors = checked;
    total_iterations += st.solver.iterations;
    theta = WithFree(base, free, x.data()).ToVector();
    ++passes;
    // New noise weights and robust weights at the estimate.
    const SensorParams est = SensorParams::FromVector(theta);
    double change = 0;
    std::vector<double> rho;
    for (size_t k : train) {
      const NormTerm t = EvalNorm(est, data.statics[k].mean[0]);
      rho.push_back(std::abs(t.norm - g) / NormSigma(t, st.mean_cov[k]));
    }
    const double scale = ResidualScale(o.robust, rho, 1);
    for (size_t i = 0; i < train.size(); ++i) {
      const double w = RobustWeight(o.robust, rho[i] / scale);
      change = std::max(change, std::abs(w - weight[train[i]]));
      weight[train[i]] = w;
    }
    if (pass + 1 >= options.reweight_passes && change <= o.robust.weight_tolerance) break;
  }
  st.solver.iterations = total_iterations;
  st.params = SensorParams::FromVector(theta);
  for (int i : kAccelGaugeFixed) st.params.alpha[i - kAlphaXY] = 0;

  // Observability and covariance at the estimate.
  const Eigen::MatrixXd fisher = NormFisher(st.params, data, st.mean_cov, weight);
  const std::string undetermined = UndeterminedParams(fisher, free, o.observability_threshold);
  if (!undetermined.empty()) {
    throw Error(
        ErrorKind::kNumerical,
        "accel: parameters " + undetermined + " are not determined by the training static poses",
        "add static poses in orientations along more directions");
  }
  const Eigen::MatrixXd cov_free = SymmetricInverse(fisher);
  SensorFit& fit = st.fit;
  fit.covariance = Embed(cov_free, free);
  // Bound: the same Fisher information with the CRB noise and unit weights.
  std::vector<Eigen::Matrix3d> crb_cov(n_static);
  const Eigen::Matrix3d crb_sample = crb_sample_cov ? *crb_sample_cov : pooled;
  for (size_t k = 0; k < n_static; ++k) {
    crb_cov[k] =
        crb_sample / static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
  }
  std::vector<double> unit(n_static, 1.0);
  fit.crb = Embed(SymmetricInverse(NormFisher(st.params, data, crb_cov, unit)), free);
  fit.crb_noise = crb_sample_cov ? "profile" : "pooled";

  // Sensitivity of the estimate to the pose means (for the gyroscope's
  // covariance): d(x) = -inv(F) sum_k j_k^T dr_k.
  st.terms.resize(n_static);
  st.sensitivity.assign(n_static, Eigen::Matrix<double, kNumParams, 3>::Zero());
  double cost = 0;
  for (size_t k = 0; k < n_static; ++k) {
    st.terms[k] = EvalNorm(st.params, data.statics[k].mean[0]);
    if (!data.statics[k].train) continue;
    const NormTerm& t = st.terms[k];
    const double s = std::sqrt(weight[k]) / NormSigma(t, st.mean_cov[k]);
    cost += s * s * (t.norm - g) * (t.norm - g);
    Eigen::VectorXd j(kNumAccelFree);
    for (int i = 0; i < kNumAccelFree; ++i) j[i] = s * t.dnorm_dtheta[free[static_cast<size_t>(i)]];
    const Eigen::MatrixXd d = -cov_free * j * (s * t.dnorm_dy);  // 9 x 3
    for (int i = 0; i < kNumAccelFree; ++i)
      st.sensitivity[k].row(free[static_cast<size_t>(i)]) = d.row(i);
  }

  fit.status = st.solver.Status();
  fit.converged = st.solver.IsSolutionUsable();
  fit.iterations = st.solver.iterations;
  fit.cost = cost;
  fit.params = st.params.ToVector();
  fit.dof = static_cast<int>(train.size()) - kNumAccelFree;
  fit.gauge = AccelGaugeText();
  for (int i : kAccelGaugeFixed) fit.fixed_params.push_back(ParamNames()[i]);
  fit.residual_unit = "mg";
  fit.robust_loss = RobustLossName(o.robust.type);
  fit.robust_scale_sigma = robust ? o.robust.scale_sigma : 0;
  fit.robust_iterations = passes;
  FinishUncertainty(&fit);

  SensorParams raw;
  if (nominal) {
    raw = *nominal;
  } else {
    raw.k = Eigen::Vector3d::Constant(st.params.k.mean());
  }
  {
    std::vector<double> rho;
    for (size_t k : train) {
      rho.push_back(std::abs(st.terms[k].norm - g) / NormSigma(st.terms[k], st.mean_cov[k]));
    }
    fit.residual_scale = ResidualScale(o.robust, rho, 1);
  }
  double sum[2] = {0, 0}, raw_sum[2] = {0, 0};
  int count[2] = {0, 0};
  for (size_t k = 0; k < n_static; ++k) {
    const StaticObservation& s = data.statics[k];
    const NormTerm& t = st.terms[k];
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
    double var = std::pow(NormSigma(t, st.mean_cov[k]), 2);
    if (!s.train) var += (t.dnorm_dtheta * fit.covariance * t.dnorm_dtheta.transpose())(0, 0);
    r.rho = std::abs(t.norm - g) / std::sqrt(var);
    r.weight = s.train ? weight[k] : 0.0;
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * fit.residual_scale;
    if (r.outlier) fit.outliers.push_back(s.id);
    const int split = s.train ? 0 : 1;
    sum[split] += (t.norm - g) * (t.norm - g);
    raw_sum[split] += (raw_c.norm() - g) * (raw_c.norm() - g);
    ++count[split];
    fit.residuals.push_back(r);
  }
  auto rms = [](double s, int n) { return n ? std::sqrt(s / n) : 0.0; };
  fit.rms_train_si = rms(sum[0], count[0]);
  fit.rms_test_si = rms(sum[1], count[1]);
  fit.rms_raw_train_si = rms(raw_sum[0], count[0]);
  fit.rms_raw_test_si = rms(raw_sum[1], count[1]);
  fit.rms_train = kMilliGPerMps2 * fit.rms_train_si;
  fit.rms_test = kMilliGPerMps2 * fit.rms_test_si;
  fit.rms_raw_train = kMilliGPerMps2 * fit.rms_raw_train_si;
  fit.rms_raw_test = kMilliGPerMps2 * fit.rms_raw_test_si;
  return st;
}

// ------------------------------------------------------------ gyroscope
struct MotionWeights {
  Eigen::Matrix<double, 3, 2> basis;  // tangent basis at the end direction
  Eigen::Matrix2d whiten;             // inverse Cholesky factor of the mismatch covariance
};

// Axis of weakest rotation over the motions at `p` (for messages).
Eigen::Vector3d WeakestRotationAxis(const SensorParams& p, const ReferenceFreeData& data) {
  Eigen::Matrix3d s = Eigen::Matrix3d::Zero();
  for (const auto& m : data.motions) {
    if (!m.train) continue;
    for (size_t j = 0; j < m.intervals.dt_s.size(); ++j) {
      const Eigen::Vector3d phi = p.Correct(m.intervals.y_mid[j]) * m.intervals.dt_s[j];
      s += phi * phi.transpose();
    }
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(s);
  return eig.eigenvectors().col(0);
}

SensorFit FitGyro(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                  const ReferenceFreeData& data, const AccelStage& accel,
                  const std::optional<SensorParams>& nominal, SolverSummary* solver_out,
                  std::string* start_text) {
  const size_t n_static = data.statics.size();
  std::vector<size_t> train_static, train_motion;
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) train_static.push_back(k);
  }
  for (size_t m = 0; m < data.motions.size(); ++m) {
    const auto& mo = data.motions[m];
    if (mo.from < 0 || mo.to < 0 || mo.from >= static_cast<int>(n_static) ||
        mo.to >= static_cast<int>(n_static)) {
      throw Error(ErrorKind::kInput,
                  "motion segment " + std::to_string(m) + " refers to static interval " +
                      std::to_string(mo.from) + " -> " + std::to_string(mo.to) +
                      ", which does not exist",
                  "re-run ingest");
    }
    if (mo.train) train_motion.push_back(m);
  }
  if (static_cast<int>(train_motion.size()) < options.min_motions) {
    throw Error(ErrorKind::kNumerical,
                "gyro: " + std::to_string(train_motion.size()) +
                    " training motions between static poses cannot determine the 12 "
                    "reference-free parameters (k_x, k_y, k_z, alpha_*; b comes from the static "
                    "poses)",
                "record at least " + std::to_string(options.min_motions) +
                    " motions between static poses (about all three axes), or train on all of "
                    "them (--split all)");
  }
  if (train_static.empty()) {
    throw Error(ErrorKind::kNumerical, "gyro: no training static pose determines the bias",
                "train on static poses too");
  }
  auto check_rotation_axes = [&](const SensorParams& p, const ParamMatrix& fisher) {
    Eigen::Matrix3d s = Eigen::Matrix3d::Zero();
    for (size_t m : train_motion) {
      const auto& iv = data.motions[m].intervals;
      for (size_t j = 0; j < iv.dt_s.size(); ++j) {
        const Eigen::Vector3d phi = p.Correct(iv.y_mid[j]) * iv.dt_s[j];
        s += phi * phi.transpose();
      }
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(s);
    const double ratio =
        std::sqrt(std::max(0.0, eig.eigenvalues()[0]) / std::max(1e-300, eig.eigenvalues()[2]));
    if (ratio >= options.min_rotation_axis_ratio) return;
    const Eigen::Vector3d axis = eig.eigenvectors().col(0);
    std::string names =
        UndeterminedParams(fisher, std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11},
                           options.min_rotation_axis_ratio * options.min_rotation_axis_ratio);
    if (names.empty()) names = "the scale and misalignments of that axis";
    throw Error(ErrorKind::kNumerical,
                "gyro: the training motions hardly turn about " + DirectionText(axis) +
                    " (accelerometer frame; RMS rotation " + std::to_string(ratio) +
                    " of that about the strongest axis), so " + names + " are not determined",
                "add motions between static poses that rotate about " + DirectionText(axis));
  };

  // Noise of single gyroscope samples and of the static means.
  const StaticNoise noise = NoiseAtStatics(o, data, 1);
  const Eigen::Matrix3d& pooled = noise.pooled;
  std::vector<Eigen::Matrix3d> whiten_static(n_static);
  for (size_t k = 0; k < n_static; ++k) whiten_static[k] = Whitener(noise.mean_cov[k]);
  // Accelerometer direction covariance per static.
  std::vector<Eigen::Matrix3d> up_cov(n_static);
  for (size_t k = 0; k < n_static; ++k) {
    up_cov[k] = accel.terms[k].du_dy * accel.mean_cov[k] * accel.terms[k].du_dy.transpose();
  }
  auto up = [&](int k) -> const Eigen::Vector3d& { return accel.terms[static_cast<size_t>(k)].u; };

  // Start: bias from the static means (weighted by samples), scale from the
  // nominal or a search.
  Eigen::Vector3d b0 = Eigen::Vector3d::Zero();
  double n_sum = 0;
  for (size_t k : train_static) {
    b0 += static_cast<double>(data.statics[k].n_samples) * data.statics[k].mean[1];
    n_sum += static_cast<double>(data.statics[k].n_samples);
  }
  b0 /= std::max(1.0, n_sum);
  SensorParams start;
  if (nominal) {
    start = *nominal;
    start.alpha.setZero();
    start.b = b0;
    *start_text += "gyro: nominal scale, bias from the static poses";
  } else {
    double best = std::numeric_limits<double>::infinity(), best_s = 1;
    const int n = std::max(2, options.scale_search_points);
    for (int i = 0; i < n; ++i) {
      const double s =
          options.scale_search_min * std::pow(options.scale_search_max / options.scale_search_min,
                                              static_cast<double>(i) / (n - 1));
      SensorParams p;
      p.k = Eigen::Vector3d::Constant(s);
      p.b = b0;
      double cost = 0;
      for (size_t m : train_motion) {
        const auto& mo = data.motions[m];
        const IntegratedRotation ir = IntegrateRotation(p, mo.intervals, false);
        cost += (ir.R.transpose() * up(mo.from) - up(mo.to)).squaredNorm();
      }
      if (cost < best) {
        best = cost;
        best_s = s;
      }
    }
    start.k = Eigen::Vector3d::Constant(best_s);
    start.b = b0;
    *start_text += "gyro: isotropic scale search, bias from the static poses";
  }

  std::vector<int> all(kNumParams);
  for (int i = 0; i < kNumParams; ++i) all[i] = i;
  ParamVector theta = start.ToVector();
  std::vector<double> w_static(n_static, 1.0), w_motion(data.motions.size(), 1.0);
  std::vector<MotionWeights> mw(data.motions.size());
  const bool robust = o.robust.type != RobustLossOptions::Type::kNone;
  const int max_passes =
      std::max(1, robust ? std::max(o.robust.max_iterations, options.reweight_passes)
                         : options.reweight_passes);

  // Residual layout: 3 per training static (b columns only), then 2 per
  // training motion (all 12 columns).
  LeastSquaresProblem problem;
  problem.num_params = kNumParams;
  problem.num_residuals = static_cast<int>(3 * train_static.size() + 2 * train_motion.size());
  for (size_t i = 0; i < train_static.size(); ++i) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        problem.jac_rows.push_back(static_cast<int>(3 * i) + r);
        problem.jac_cols.push_back(kBx + c);
      }
    }
  }
  const int motion_row0 = static_cast<int>(3 * train_static.size());
  for (size_t i = 0; i < train_motion.size(); ++i) {
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < kNumParams; ++c) {
        problem.jac_rows.push_back(motion_row0 + static_cast<int>(2 * i) + r);
        problem.jac_cols.push_back(c);
      }
    }
  }
  const size_t static_nnz = 9 * train_static.size();

  auto update_motion_weights = [&](const SensorParams& p) {
    for (size_t m = 0; m < data.motions.size(); ++m) {
      const auto& mo = data.motions[m];
      const IntegratedRotation ir = IntegrateRotation(p, mo.intervals, false, &pooled);
      const Eigen::Vector3d w = ir.R.transpose() * up(mo.from);
      const Eigen::Matrix3d sw = Skew(w);
      mw[m].basis = TangentBasis(up(mo.to));
      const Eigen::Matrix3d cov3 = sw * ir.noise_cov * sw.transpose() + up_cov[mo.to] +
                                   ir.R.transpose() * up_cov[mo.from] * ir.R;
      const Eigen::Matrix2d cov2 = mw[m].basis.transpose() * cov3 * mw[m].basis;
      Eigen::LLT<Eigen::Matrix2d> llt(cov2);
      mw[m].whiten =
          llt.info() == Eigen::Success
              ? Eigen::Matrix2d(llt.matrixL().solve(Eigen::Matrix2d::Identity()))
              : Eigen::Matrix2d(
                    cov2.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal());
    }
  };
  // Whitened mismatch of motion m and its Jacobian (2 x 12).
  auto motion_residual = [&](const SensorParams& p, size_t m, Eigen::Vector2d* e,
                             Eigen::Matrix<double, 2, kNumParams>* j, Eigen::Vector3d* w_out,
                             Eigen::Matrix3d* r_out) {
    const auto& mo = data.motions[m];
    const IntegratedRotation ir = IntegrateRotation(p, mo.intervals, j != nullptr);
    const Eigen::Vector3d w = ir.R.transpose() * up(mo.from);
    *e = mw[m].whiten * (mw[m].basis.transpose() * (w - up(mo.to)));
    if (j) *j = mw[m].whiten * mw[m].basis.transpose() * Skew(w) * ir.J_phi_theta;
    if (w_out) *w_out = w;
    if (r_out) *r_out = ir.R;
  };

  // Refuse motion sets that leave an axis without rotation (at the start).
  {
    const SensorParams p0 = SensorParams::FromVector(theta);
    update_motion_weights(p0);
    ParamMatrix h0 = ParamMatrix::Zero();
    for (size_t k : train_static) {
      Eigen::Matrix<double, 3, kNumParams> j = Eigen::Matrix<double, 3, kNumParams>::Zero();
      j.block<3, 3>(0, kBx) = whiten_static[k];
      h0 += j.transpose() * j;
    }
    for (size_t m : train_motion) {
      Eigen::Vector2d e;
      Eigen::Matrix<double, 2, kNumParams> j;
      motion_residual(p0, m, &e, &j, nullptr, nullptr);
      h0 += j.transpose() * j;
    }
    check_rotation_axes(p0, h0);
  }

  SolverSummary solver;
  int passes = 0, total_iterations = 0, checked = 0;
  for (int pass = 0; pass < max_passes; ++pass) {
    update_motion_weights(SensorParams::FromVector(theta));
    std::vector<double> x(theta.data(), theta.data() + kNumParams);
    SetBounds(all, nominal, o, options.bias_bound_si[1], &problem, &x);
    problem.evaluate = [&](const double* px, double* r, double* jac) {
      const SensorParams p = SensorParams::FromVector(Eigen::Map<const ParamVector>(px));
      for (size_t i = 0; i < train_static.size(); ++i) {
        const size_t k = train_static[i];
        const double s = std::sqrt(w_static[k]);
        Eigen::Map<Eigen::Vector3d>(r + 3 * i) =
            s * whiten_static[k] * (data.statics[k].mean[1] - p.b);
        if (jac) {
          for (int rr = 0; rr < 3; ++rr) {
            for (int c = 0; c < 3; ++c) jac[9 * i + 3 * rr + c] = -s * whiten_static[k](rr, c);
          }
        }
      }
      for (size_t i = 0; i < train_motion.size(); ++i) {
        const size_t m = train_motion[i];
        const double s = std::sqrt(w_motion[m]);
        Eigen::Vector2d e;
        Eigen::Matrix<double, 2, kNumParams> j;
        motion_residual(p, m, &e, jac ? &j : nullptr, nullptr, nullptr);
        r[motion_row0 + 2 * i] = s * e[0];
        r[motion_row0 + 2 * i + 1] = s * e[1];
        if (jac) {
          for (int rr = 0; rr < 2; ++rr) {
            for (int c = 0; c < kNumParams; ++c) {
              jac[static_nnz + (2 * i + rr) * kNumParams + c] = s * j(rr, c);
            }
          }
        }
      }
      return true;
    };
    SolverOptions so = o.solver;
    so.start_is_near_optimum = pass > 0;
    so.check_derivatives = o.solver.check_derivatives && pass == 0;
    solver = SolveLeastSquares(so, problem, &x);
    if (pass == 0) checked = solver.derivative_check_errors;
    total_iterations += solver.iterations;
    theta = Eigen::Map<const ParamVector>(x.data());
    ++passes;
    // Robust weights at the estimate (noise weights refresh at the next pass).
    const SensorParams est = SensorParams::FromVector(theta);
    update_motion_weights(est);
    double change = 0;
    std::vector<double> rho_s, rho_m;
    for (size_t k : train_static) {
      rho_s.push_back((whiten_static[k] * (data.statics[k].mean[1] - est.b)).norm() /
                      std::sqrt(3.0));
    }
    for (size_t m : train_motion) {
      Eigen::Vector2d e;
      motion_residual(est, m, &e, nullptr, nullptr, nullptr);
      rho_m.push_back(e.norm() / std::sqrt(2.0));
    }
    const double scale_s = ResidualScale(o.robust, rho_s, 3);
    const double scale_m = ResidualScale(o.robust, rho_m, 2);
    for (size_t i = 0; i < train_static.size(); ++i) {
      const double w = RobustWeight(o.robust, rho_s[i] / scale_s);
      change = std::max(change, std::abs(w - w_static[train_static[i]]));
      w_static[train_static[i]] = w;
    }
    for (size_t i = 0; i < train_motion.size(); ++i) {
      const double w = RobustWeight(o.robust, rho_m[i] / scale_m);
      change = std::max(change, std::abs(w - w_motion[train_motion[i]]));
      w_motion[train_motion[i]] = w;
    }
    if (pass + 1 >= options.reweight_passes && change <= o.robust.weight_tolerance) break;
  }
  solver.iterations = total_iterations;
  solver.derivative_check_errors = checked;
  *solver_out = solver;
  const SensorParams est = SensorParams::FromVector(theta);

  // Jacobian at the estimate, Fisher information, observability.
  ParamMatrix h = ParamMatrix::Zero();
  std::vector<Eigen::Matrix<double, 2, kNumParams>> j_motion(data.motions.size());
  std::vector<Eigen::Vector2d> e_motion(data.motions.size());
  std::vector<Eigen::Vector3d> w_motion_vec(data.motions.size());
  std::vector<Eigen::Matrix3d> r_motion(data.motions.size());
  for (size_t m = 0; m < data.motions.size(); ++m) {
    motion_residual(est, m, &e_motion[m], &j_motion[m], &w_motion_vec[m], &r_motion[m]);
  }
  double cost = 0;
  for (size_t k : train_static) {
    Eigen::Matrix<double, 3, kNumParams> j = Eigen::Matrix<double, 3, kNumParams>::Zero();
    j.block<3, 3>(0, kBx) = -std::sqrt(w_static[k]) * whiten_static[k];
    h += j.transpose() * j;
    cost += w_static[k] * (whiten_static[k] * (data.statics[k].mean[1] - est.b)).squaredNorm();
  }
  for (size_t m : train_motion) {
    const Eigen::Matrix<double, 2, kNumParams> j = std::sqrt(w_motion[m]) * j_motion[m];
    h += j.transpose() * j;
    cost += w_motion[m] * e_motion[m].squaredNorm();
  }
  const std::string undetermined = UndeterminedParams(h, all, o.observability_threshold);
  if (!undetermined.empty()) {
    const Eigen::Vector3d axis = WeakestRotationAxis(est, data);
    throw Error(ErrorKind::kNumerical,
                "gyro: parameters " + undetermined +
                    " are not determined by the training motions (least rotation about " +
                    DirectionText(axis) + " in the accelerometer frame)",
                "add motions between static poses that rotate about " + DirectionText(axis));
  }
  const ParamMatrix h_inv = SymmetricInverse(h);

  // Delta-method covariance: every noise source's effect on J^T r.
  ParamMatrix meat = ParamMatrix::Zero();
  for (size_t k : train_static) {
    // Unit noise of the whitened static mean: J^T A = J_k^T (identity A).
    Eigen::Matrix<double, 3, kNumParams> j = Eigen::Matrix<double, 3, kNumParams>::Zero();
    j.block<3, 3>(0, kBx) = -std::sqrt(w_static[k]) * whiten_static[k];
    meat += j.transpose() * j;
  }
  std::vector<Eigen::Matrix<double, kNumParams, 3>> z(data.motions.size());
  ParamMatrix y = ParamMatrix::Zero();
  for (size_t m : train_motion) {
    const auto& mo = data.motions[m];
    const Eigen::Matrix<double, kNumParams, 2> jt =
        std::sqrt(w_motion[m]) * j_motion[m].transpose();
    z[m] = jt * mw[m].whiten * mw[m].basis.transpose();
    // Gyro noise integrated over the motion.
    const IntegratedRotation ir = IntegrateRotation(est, mo.intervals, false, &pooled);
    Eigen::LLT<Eigen::Matrix3d> q_llt(ir.noise_cov);
    const Eigen::Matrix3d q_half =
        q_llt.info() == Eigen::Success ? Eigen::Matrix3d(q_llt.matrixL()) : Eigen::Matrix3d::Zero();
    const Eigen::Matrix<double, kNumParams, 3> a = z[m] * Skew(w_motion_vec[m]) * q_half;
    meat += a * a.transpose();
    y += z[m] *
         (r_motion[m].transpose() * accel.terms[mo.from].du_dtheta - accel.terms[mo.to].du_dtheta);
  }
  for (size_t k = 0; k < n_static; ++k) {
    Eigen::LLT<Eigen::Matrix3d> llt(accel.mean_cov[k]);
    const Eigen::Matrix3d half = llt.matrixL();
    Eigen::Matrix<double, kNumParams, 3> a = y * accel.sensitivity[k] * half;
    const Eigen::Matrix3d direct = accel.terms[k].du_dy * half;
    for (size_t m : train_motion) {
      const auto& mo = data.motions[m];
      if (mo.from == static_cast<int>(k)) a += z[m] * r_motion[m].transpose() * direct;
      if (mo.to == static_cast<int>(k)) a -= z[m] * direct;
    }
    meat += a * a.transpose();
  }

  SensorFit fit;
  fit.status = solver.Status();
  fit.converged = solver.IsSolutionUsable();
  fit.iterations = solver.iterations;
  fit.cost = cost;
  fit.params = theta;
  fit.covariance = h_inv * meat * h_inv;
  fit.covariance = 0.5 * (fit.covariance + fit.covariance.transpose()).eval();
  fit.dof = problem.num_residuals - kNumParams;
  fit.gauge = GyroGaugeText();
  fit.residual_unit = "deg";
  fit.robust_loss = RobustLossName(o.robust.type);
  fit.robust_scale_sigma = robust ? o.robust.scale_sigma : 0;
  fit.robust_iterations = passes;

  SensorParams raw;
  if (nominal) {
    raw = *nominal;
  } else {
    raw.k = Eigen::Vector3d::Constant(est.k.mean());
  }
  double scale_static = 1, scale_motion = 1;
  {
    std::vector<double> rho_s, rho_m;
    for (size_t k : train_static) {
      rho_s.push_back((whiten_static[k] * (data.statics[k].mean[1] - est.b)).norm() /
                      std::sqrt(3.0));
    }
    for (size_t m : train_motion) rho_m.push_back(e_motion[m].norm() / std::sqrt(2.0));
    scale_static = ResidualScale(o.robust, rho_s, 3);
    scale_motion = ResidualScale(o.robust, rho_m, 2);
    fit.residual_scale = scale_motion;
  }
  double sum[2] = {0, 0}, raw_sum[2] = {0, 0};
  int count[2] = {0, 0};
  for (size_t m = 0; m < data.motions.size(); ++m) {
    const auto& mo = data.motions[m];
    const StaticObservation& to = data.statics[static_cast<size_t>(mo.to)];
    const IntegratedRotation raw_ir = IntegrateRotation(raw, mo.intervals, false);
    PoseResidual r;
    r.pose = to.id;
    r.train = mo.train;
    r.kind = "motion";
    r.unit = "deg";
    r.residual_si = up(mo.to) - w_motion_vec[m];
    r.raw_residual_si = up(mo.to) - raw_ir.R.transpose() * up(mo.from);
    r.residual = kDegPerRad * r.residual_si;
    r.raw_residual = kDegPerRad * r.raw_residual_si;
    if (mo.train) {
      r.rho = e_motion[m].norm() / std::sqrt(2.0);
    } else {
      // Whitened mismatch; the estimate's uncertainty adds J Cov J^T.
      const Eigen::Matrix2d c =
          Eigen::Matrix2d::Identity() + j_motion[m] * fit.covariance * j_motion[m].transpose();
      r.rho = std::sqrt(e_motion[m].dot(c.ldlt().solve(e_motion[m])) / 2.0);
    }
    r.weight = mo.train ? w_motion[m] : 0.0;
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * scale_motion;
    const int split = mo.train ? 0 : 1;
    sum[split] += r.residual_si.squaredNorm();
    raw_sum[split] += r.raw_residual_si.squaredNorm();
    ++count[split];
    fit.residuals.push_back(r);
  }
  for (size_t k = 0; k < n_static; ++k) {
    const StaticObservation& s = data.statics[k];
    PoseResidual r;
    r.pose = s.id;
    r.train = s.train;
    r.kind = "pose";
    r.unit = "deg/s";
    r.residual_si = est.Correct(s.mean[1]);
    r.raw_residual_si = raw.Correct(s.mean[1]);
    r.residual = kDegPerRad * r.residual_si;
    r.raw_residual = kDegPerRad * r.raw_residual_si;
    if (s.train) {
      r.rho = (whiten_static[k] * (s.mean[1] - est.b)).norm() / std::sqrt(3.0);
    } else {
      const Eigen::Matrix3d w_inv = whiten_static[k].inverse();
      const Eigen::Matrix3d c = w_inv * w_inv.transpose() + fit.covariance.block<3, 3>(kBx, kBx);
      r.rho = (Whitener(c) * (s.mean[1] - est.b)).norm() / std::sqrt(3.0);
    }
    r.weight = s.train ? w_static[k] : 0.0;
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * scale_static;
    fit.residuals.push_back(r);
  }
  for (const PoseResidual& r : fit.residuals) {
    if (r.outlier &&
        std::find(fit.outliers.begin(), fit.outliers.end(), r.pose) == fit.outliers.end()) {
      fit.outliers.push_back(r.pose);
    }
  }
  std::sort(fit.outliers.begin(), fit.outliers.end());
  auto rms = [](double s, int n) { return n ? std::sqrt(s / n) : 0.0; };
  fit.rms_train_si = rms(sum[0], count[0]);
  fit.rms_test_si = rms(sum[1], count[1]);
  fit.rms_raw_train_si = rms(raw_sum[0], count[0]);
  fit.rms_raw_test_si = rms(raw_sum[1], count[1]);
  fit.rms_train = kDegPerRad * fit.rms_train_si;
  fit.rms_test = kDegPerRad * fit.rms_test_si;
  fit.rms_raw_train = kDegPerRad * fit.rms_raw_train_si;
  fit.rms_raw_test = kDegPerRad * fit.rms_raw_test_si;
  return fit;
}

// ------------------------------------------------------------ joint refinement
// One-stage refinement of both sensors from the sequential estimate (see
// ReferenceFreeOptions::joint). Unknowns: the 9 free accelerometer
// parameters, the 12 gyroscope parameters and the gravity direction u_k of
// every static that carries one (training statics and the end points of
// training motions), u_k = (u0_k + B_k d_k) / |u0_k + B_k d_k| with B_k the
// tangent basis at the pass's centre u0_k. Residuals, all whitened by their
// covariance at the start of the pass:
//   accelerometer mean of static k, c_k = T inv(K) (y_k - b) in polar form,
//     (|c_k| - g, B_k^T (c_k / |c_k| - u_k)); the norm row only for training
//     statics (a test static enters through its direction alone, so its norm
//     stays held out);
//   gyroscope mean of a training static, y_k - b;
//   training motion from a to b: B_b^T (R^T u_a - u_b), gyroscope noise only
//     (the directions' noise is in the accelerometer rows).
// The robust weights of the sequential stages are kept.
struct JointOutcome {
  SensorParams accel, gyro;
  ParamMatrix cov_accel = ParamMatrix::Zero(), cov_gyro = ParamMatrix::Zero();
  std::vector<Eigen::Vector3d> up;  // per static
  SolverSummary solver;
  double cost_accel = 0, cost_gyro = 0;
};

JointOutcome JointRefine(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                         const ReferenceFreeData& data,
                         const std::array<std::optional<SensorParams>, 2>& nominal,
                         const AccelStage& accel, const SensorFit& gyro_fit) {
  const auto& free = AccelGaugeFree();
  const double g = data.gravity_mps2;
  const size_t n_static = data.statics.size();
  constexpr int kNa = kNumAccelFree, kNg = kNumParams, kNt = kNa + kNg;

  // Directions as parameters.
  std::vector<int> att(n_static, -1);
  int n_att = 0;
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) att[k] = n_att++;
  }
  std::vector<size_t> train_motion;
  for (size_t m = 0; m < data.motions.size(); ++m) {
    const auto& mo = data.motions[m];
    if (!mo.train) continue;
    if (mo.from == mo.to) {
      throw Error(ErrorKind::kInput,
                  "motion segment " + std::to_string(m) + " starts and ends at static interval " +
                      std::to_string(mo.from),
                  "re-run ingest");
    }
    train_motion.push_back(m);
    for (int k : {mo.from, mo.to}) {
      if (att[static_cast<size_t>(k)] < 0) att[static_cast<size_t>(k)] = n_att++;
    }
  }
  std::vector<size_t> train_static;
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) train_static.push_back(k);
  }
  // Robust weights of the sequential stages (accelerometer residuals are one
  // per static; the gyroscope's are the motions, then the statics).
  std::vector<double> w_accel(n_static, 1.0), w_gstatic(n_static, 1.0),
      w_motion(data.motions.size(), 1.0);
  for (size_t k = 0; k < n_static && k < accel.fit.residuals.size(); ++k) {
    if (data.statics[k].train) w_accel[k] = accel.fit.residuals[k].weight;
  }
  for (size_t m = 0; m < data.motions.size() && m < gyro_fit.residuals.size(); ++m) {
    if (data.motions[m].train) w_motion[m] = gyro_fit.residuals[m].weight;
  }
  for (size_t k = 0; k < n_static && data.motions.size() + k < gyro_fit.residuals.size(); ++k) {
    if (data.statics[k].train) w_gstatic[k] = gyro_fit.residuals[data.motions.size() + k].weight;
  }

  // Gyroscope noise: pooled per-sample covariance, whitened static means.
  const StaticNoise noise = NoiseAtStatics(o, data, 1);
  const Eigen::Matrix3d& pooled = noise.pooled;
  std::vector<Eigen::Matrix3d> whiten_static(n_static);
  for (size_t k = 0; k < n_static; ++k) whiten_static[k] = Whitener(noise.mean_cov[k]);

  // Residual layout and sparsity: accelerometer rows per attitude static,
  // gyroscope static rows, motion rows.
  std::vector<int> accel_row0(n_static, -1), accel_rows(n_static, 0);
  LeastSquaresProblem problem;
  problem.num_params = kNt + 2 * n_att;
  int row = 0;
  auto add_row = [&](int r, const std::vector<int>& cols) {
    for (int c : cols) {
      problem.jac_rows.push_back(r);
      problem.jac_cols.push_back(c);
    }
  };
  std::vector<int> accel_cols(kNa + 2);
  for (size_t k = 0; k < n_static; ++k) {
    if (att[k] < 0) continue;
    accel_row0[k] = row;
    accel_rows[k] = data.statics[k].train ? 3 : 2;
    for (int i = 0; i < kNa; ++i) accel_cols[i] = i;
    accel_cols[kNa] = kNt + 2 * att[k];
    accel_cols[kNa + 1] = kNt + 2 * att[k] + 1;
    for (int r = 0; r < accel_rows[k]; ++r) add_row(row + r, accel_cols);
    row += accel_rows[k];
  }
  const int gstatic_row0 = row;
  for (size_t i = 0; i < train_static.size(); ++i) {
    for (int r = 0; r < 3; ++r) add_row(row + r, {kNa + kBx, kNa + kBy, kNa + kBz});
    row += 3;
  }
  const int motion_row0 = row;
  for (size_t m : train_motion) {
    const auto& mo = data.motions[m];
    std::vector<int> cols;
    for (int i = 0; i < kNg; ++i) cols.push_back(kNa + i);
    for (int k : {mo.from, mo.to}) {
      cols.push_back(kNt + 2 * att[static_cast<size_t>(k)]);
      cols.push_back(kNt + 2 * att[static_cast<size_t>(k)] + 1);
    }
    for (int r = 0; r < 2; ++r) add_row(row + r, cols);
    row += 2;
  }
  problem.num_residuals = row;

  // State: parameters and direction centres.
  std::vector<double> theta_a(kNa);
  for (int i = 0; i < kNa; ++i) theta_a[i] = accel.params.ToVector()[free[static_cast<size_t>(i)]];
  ParamVector theta_g = gyro_fit.params;
  std::vector<Eigen::Vector3d> u0(n_static);
  std::vector<Eigen::Matrix<double, 3, 2>> basis(n_static);
  for (size_t k = 0; k < n_static; ++k) u0[k] = accel.terms[k].u;
  const ParamVector accel_base = accel.params.ToVector();

  // Whiteners of the pass (fixed while solving).
  std::vector<Eigen::Matrix3d> w_acc(n_static, Eigen::Matrix3d::Zero());
  std::vector<Eigen::Matrix2d> w_mot(data.motions.size(), Eigen::Matrix2d::Zero());
  auto update_weights = [&](const SensorParams& pa, const SensorParams& pg) {
    for (size_t k = 0; k < n_static; ++k) {
      basis[k] = TangentBasis(u0[k]);
      if (att[k] < 0) continue;
      const NormTerm t = EvalNorm(pa, data.statics[k].mean[0]);
      Eigen::Matrix3d jy;
      jy.row(0) = t.dnorm_dy;
      jy.bottomRows<2>() = basis[k].transpose() * t.du_dy;
      const Eigen::Matrix3d cov = jy * accel.mean_cov[k] * jy.transpose();
      if (data.statics[k].train) {
        w_acc[k] = Whitener(cov);
      } else {
        const Eigen::Matrix2d c2 = cov.bottomRightCorner<2, 2>();
        Eigen::LLT<Eigen::Matrix2d> llt(c2);
        w_acc[k].setZero();
        w_acc[k].topLeftCorner<2, 2>() =
            llt.info() == Eigen::Success
                ? Eigen::Matrix2d(llt.matrixL().solve(Eigen::Matrix2d::Identity()))
                : Eigen::Matrix2d(
                      c2.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal());
      }
    }
    for (size_t m : train_motion) {
      const auto& mo = data.motions[m];
      const IntegratedRotation ir = IntegrateRotation(pg, mo.intervals, false, &pooled);
      const Eigen::Matrix3d sw = Skew(ir.R.transpose() * u0[static_cast<size_t>(mo.from)]);
      const auto& b = basis[static_cast<size_t>(mo.to)];
      const Eigen::Matrix2d c2 = b.transpose() * sw * ir.noise_cov * sw.transpose() * b;
      Eigen::LLT<Eigen::Matrix2d> llt(c2);
      w_mot[m] = llt.info() == Eigen::Success
                     ? Eigen::Matrix2d(llt.matrixL().solve(Eigen::Matrix2d::Identity()))
                     : Eigen::Matrix2d(
                           c2.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal());
    }
  };
  auto direction = [&](size_t k, const double* x, Eigen::Matrix<double, 3, 2>* j) {
    const Eigen::Vector3d v = u0[k] + basis[k] * Eigen::Vector2d(x[0], x[1]);
    const double n = v.norm();
    const Eigen::Vector3d u = v / n;
    if (j) *j = (Eigen::Matrix3d::Identity() - u * u.transpose()) * basis[k] / n;
    return u;
  };
  double cost_parts[2] = {0, 0};
  // Residuals and Jacobian values (in the sparsity order above).
  auto evaluate = [&](const double* px, double* r, double* jac) {
    const SensorParams pa = WithFree(accel_base, free, px);
    const SensorParams pg = SensorParams::FromVector(Eigen::Map<const ParamVector>(px + kNa));
    const double* pd = px + kNt;
    std::vector<Eigen::Vector3d> u(n_static);
    std::vector<Eigen::Matrix<double, 3, 2>> du(n_static);
    for (size_t k = 0; k < n_static; ++k) {
      if (att[k] >= 0) u[k] = direction(k, pd + 2 * att[k], &du[k]);
    }
    size_t nz = 0;
    cost_parts[0] = cost_parts[1] = 0;
    for (size_t k = 0; k < n_static; ++k) {
      if (att[k] < 0) continue;
      const NormTerm t = EvalNorm(pa, data.statics[k].mean[0]);
      const int nr = accel_rows[k];
      const double s = std::sqrt(w_accel[k]);
      Eigen::Vector3d e;
      e[0] = t.norm - g;
      e.tail<2>() = basis[k].transpose() * (t.u - u[k]);
      Eigen::Matrix<double, 3, kNa + 2> j = Eigen::Matrix<double, 3, kNa + 2>::Zero();
      for (int i = 0; i < kNa; ++i) {
        const int p = free[static_cast<size_t>(i)];
        j(0, i) = t.dnorm_dtheta[p];
        j.block<2, 1>(1, i) = basis[k].transpose() * t.du_dtheta.col(p);
      }
      j.block<2, 2>(1, kNa) = -basis[k].transpose() * du[k];
      Eigen::Vector3d we;
      Eigen::Matrix<double, 3, kNa + 2> wj;
      if (nr == 3) {
        we = s * w_acc[k] * e;
        wj = s * w_acc[k] * j;
      } else {
        we.setZero();
        wj.setZero();
        we.head<2>() = s * w_acc[k].topLeftCorner<2, 2>() * e.tail<2>();
        wj.topRows<2>() = s * w_acc[k].topLeftCorner<2, 2>() * j.bottomRows<2>();
      }
      for (int rr = 0; rr < nr; ++rr) {
        r[accel_row0[k] + rr] = we[rr];
        cost_parts[0] += we[rr] * we[rr];
        if (jac) {
          for (int c = 0; c < kNa + 2; ++c) jac[nz++] = wj(rr, c);
        }
      }
    }
    for (size_t i = 0; i < train_static.size(); ++i) {
      const size_t k = train_static[i];
      const double s = std::sqrt(w_gstatic[k]);
      const Eigen::Vector3d e = s * whiten_static[k] * (data.statics[k].mean[1] - pg.b);
      Eigen::Map<Eigen::Vector3d>(r + gstatic_row0 + 3 * i) = e;
      cost_parts[1] += e.squaredNorm();
      if (jac) {
        for (int rr = 0; rr < 3; ++rr) {
          for (int c = 0; c < 3; ++c) jac[nz++] = -s * whiten_static[k](rr, c);
        }
      }
    }
    for (size_t i = 0; i < train_motion.size(); ++i) {
      const size_t m = train_motion[i];
      const auto& mo = data.motions[m];
      const size_t a = static_cast<size_t>(mo.from), b = static_cast<size_t>(mo.to);
      const double s = std::sqrt(w_motion[m]);
      const IntegratedRotation ir = IntegrateRotation(pg, mo.intervals, jac != nullptr);
      const Eigen::Vector3d w = ir.R.transpose() * u[a];
      const Eigen::Matrix<double, 2, 3> wb = s * w_mot[m] * basis[b].transpose();
      const Eigen::Vector2d e = wb * (w - u[b]);
      r[motion_row0 + 2 * i] = e[0];
      r[motion_row0 + 2 * i + 1] = e[1];
      cost_parts[1] += e.squaredNorm();
      if (jac) {
        Eigen::Matrix<double, 2, kNg + 4> j;
        j.leftCols<kNg>() = wb * Skew(w) * ir.J_phi_theta;
        j.block<2, 2>(0, kNg) = wb * ir.R.transpose() * du[a];
        j.block<2, 2>(0, kNg + 2) = -wb * du[b];
        for (int rr = 0; rr < 2; ++rr) {
          for (int c = 0; c < kNg + 4; ++c) jac[nz++] = j(rr, c);
        }
      }
    }
    return true;
  };
  problem.evaluate = evaluate;

  // Bounds: the sequential stages' bounds on both sensors' parameters.
  {
    LeastSquaresProblem pa, pg;
    std::vector<double> xa = theta_a, xg(theta_g.data(), theta_g.data() + kNg);
    std::vector<int> all(kNg);
    for (int i = 0; i < kNg; ++i) all[i] = i;
    SetBounds(free, nominal[0], o, options.bias_bound_si[0], &pa, &xa);
    SetBounds(all, nominal[1], o, options.bias_bound_si[1], &pg, &xg);
    problem.lower = pa.lower;
    problem.upper = pa.upper;
    problem.lower.insert(problem.lower.end(), pg.lower.begin(), pg.lower.end());
    problem.upper.insert(problem.upper.end(), pg.upper.begin(), pg.upper.end());
    problem.lower.resize(static_cast<size_t>(problem.num_params), -kInfiniteBound);
    problem.upper.resize(static_cast<size_t>(problem.num_params), kInfiniteBound);
    theta_a = xa;
    theta_g = Eigen::Map<const ParamVector>(xg.data());
  }

  JointOutcome out;
  std::vector<double> x(static_cast<size_t>(problem.num_params), 0.0);
  int total_iterations = 0, checked = 0;
  const int passes = std::max(1, options.reweight_passes);
  for (int pass = 0; pass < passes; ++pass) {
    std::copy(theta_a.begin(), theta_a.end(), x.begin());
    std::copy(theta_g.data(), theta_g.data() + kNg, x.begin() + kNa);
    std::fill(x.begin() + kNt, x.end(), 0.0);
    update_weights(WithFree(accel_base, free, theta_a.data()), SensorParams::FromVector(theta_g));
    SolverOptions so = o.solver;
    so.start_is_near_optimum = true;
    so.check_derivatives = o.solver.check_derivatives && pass == 0;
    out.solver = SolveLeastSquares(so, problem, &x);
    if (pass == 0) checked = out.solver.derivative_check_errors;
    total_iterations += out.solver.iterations;
    std::copy(x.begin(), x.begin() + kNa, theta_a.begin());
    theta_g = Eigen::Map<const ParamVector>(x.data() + kNa);
    for (size_t k = 0; k < n_static; ++k) {
      if (att[k] >= 0) u0[k] = direction(k, x.data() + kNt + 2 * att[k], nullptr);
    }
  }
  out.solver.iterations = total_iterations;
  out.solver.derivative_check_errors = checked;
  out.accel = WithFree(accel_base, free, theta_a.data());
  for (int i : kAccelGaugeFixed) out.accel.alpha[i - kAlphaXY] = 0;
  out.gyro = SensorParams::FromVector(theta_g);

  // Gauss-Newton information at the estimate (directions re-centred, d = 0),
  // directions eliminated by the Schur complement.
  std::copy(theta_a.begin(), theta_a.end(), x.begin());
  std::copy(theta_g.data(), theta_g.data() + kNg, x.begin() + kNa);
  std::fill(x.begin() + kNt, x.end(), 0.0);
  for (size_t k = 0; k < n_static; ++k) basis[k] = TangentBasis(u0[k]);
  std::vector<double> res(static_cast<size_t>(problem.num_residuals));
  std::vector<double> jv(problem.jac_rows.size());
  evaluate(x.data(), res.data(), jv.data());
  out.cost_accel = cost_parts[0];
  out.cost_gyro = cost_parts[1];
  Eigen::MatrixXd jd = Eigen::MatrixXd::Zero(problem.num_residuals, problem.num_params);
  for (size_t i = 0; i < jv.size(); ++i) jd(problem.jac_rows[i], problem.jac_cols[i]) += jv[i];
  const Eigen::MatrixXd h = jd.transpose() * jd;
  const int nd = problem.num_params - kNt;
  const Eigen::MatrixXd h_tt = h.topLeftCorner(kNt, kNt);
  const Eigen::MatrixXd h_td = h.topRightCorner(kNt, nd);
  const Eigen::MatrixXd h_dd = h.bottomRightCorner(nd, nd);
  const Eigen::MatrixXd schur = h_tt - h_td * SymmetricInverse(h_dd) * h_td.transpose();
  const Eigen::MatrixXd cov = SymmetricInverse(schur);
  out.cov_accel = Embed(cov.topLeftCorner(kNa, kNa), free);
  out.cov_gyro = cov.bottomRightCorner(kNg, kNg);
  out.up.resize(n_static);
  for (size_t k = 0; k < n_static; ++k) {
    out.up[k] = att[k] >= 0 ? u0[k] : out.accel.Correct(data.statics[k].mean[0]).normalized();
  }
  return out;
}

// Rewrites the per-pose residuals, RMS and outlier flags of both sensors'
// fits for the joint estimate (the raw residuals and weights are kept).
void UpdateJointResiduals(const StaticFitOptions& o, const ReferenceFreeData& data,
                          const AccelStage& accel, const JointOutcome& j,
                          std::array<SensorFit, 2>* fits) {
  const double g = data.gravity_mps2;
  const size_t n_static = data.statics.size();
  auto rms = [](double s, int n) { return n ? std::sqrt(s / n) : 0.0; };
  {
    SensorFit& fit = (*fits)[0];
    std::vector<double> rho;
    double sum[2] = {0, 0};
    int count[2] = {0, 0};
    std::vector<NormTerm> terms(n_static);
    for (size_t k = 0; k < n_static && k < fit.residuals.size(); ++k) {
      const StaticObservation& s = data.statics[k];
      terms[k] = EvalNorm(j.accel, s.mean[0]);
      const NormTerm& t = terms[k];
      PoseResidual& r = fit.residuals[k];
      r.residual_si = t.c - g * t.u;
      r.residual = kMilliGPerMps2 * r.residual_si;
      double var = std::pow(NormSigma(t, accel.mean_cov[k]), 2);
      if (!s.train) var += (t.dnorm_dtheta * fit.covariance * t.dnorm_dtheta.transpose())(0, 0);
      r.rho = std::abs(t.norm - g) / std::sqrt(var);
      if (s.train) rho.push_back(r.rho);
      const int split = s.train ? 0 : 1;
      sum[split] += (t.norm - g) * (t.norm - g);
      ++count[split];
    }
    fit.residual_scale = ResidualScale(o.robust, rho, 1);
    fit.outliers.clear();
    for (size_t k = 0; k < n_static && k < fit.residuals.size(); ++k) {
      PoseResidual& r = fit.residuals[k];
      r.outlier = r.rho > o.robust.outlier_threshold_sigma * fit.residual_scale;
      if (r.outlier) fit.outliers.push_back(r.pose);
    }
    fit.rms_train_si = rms(sum[0], count[0]);
    fit.rms_test_si = rms(sum[1], count[1]);
    fit.rms_train = kMilliGPerMps2 * fit.rms_train_si;
    fit.rms_test = kMilliGPerMps2 * fit.rms_test_si;
  }
  {
    SensorFit& fit = (*fits)[1];
    const StaticNoise noise = NoiseAtStatics(o, data, 1);
    const Eigen::Matrix3d& pooled = noise.pooled;
    std::vector<Eigen::Matrix3d> up_cov(n_static);
    for (size_t k = 0; k < n_static; ++k) {
      const NormTerm t = EvalNorm(j.accel, data.statics[k].mean[0]);
      up_cov[k] = t.du_dy * accel.mean_cov[k] * t.du_dy.transpose();
    }
    std::vector<double> rho_s, rho_m;
    double sum[2] = {0, 0};
    int count[2] = {0, 0};
    const size_t n_motion = data.motions.size();
    for (size_t m = 0; m < n_motion && m < fit.residuals.size(); ++m) {
      const auto& mo = data.motions[m];
      const size_t a = static_cast<size_t>(mo.from), b = static_cast<size_t>(mo.to);
      const IntegratedRotation ir = IntegrateRotation(j.gyro, mo.intervals, true, &pooled);
      const Eigen::Vector3d w = ir.R.transpose() * j.up[a];
      const Eigen::Matrix3d sw = Skew(w);
      const Eigen::Matrix<double, 3, 2> basis = TangentBasis(j.up[b]);
      // Gyroscope noise, both directions' uncertainty (the accelerometer's
      // direction noise, an upper bound for the jointly estimated directions)
      // and the parameters' uncertainty.
      const Eigen::Matrix<double, 2, kNumParams> jt = basis.transpose() * sw * ir.J_phi_theta;
      Eigen::Matrix2d c =
          basis.transpose() *
          (sw * ir.noise_cov * sw.transpose() +
           (mo.train ? Eigen::Matrix3d::Zero()
                     : Eigen::Matrix3d(up_cov[b] + ir.R.transpose() * up_cov[a] * ir.R))) *
          basis;
      if (!mo.train) c += jt * fit.covariance * jt.transpose();
      const Eigen::Vector2d e = basis.transpose() * (w - j.up[b]);
      PoseResidual& r = fit.residuals[m];
      r.residual_si = j.up[b] - w;
      r.residual = kDegPerRad * r.residual_si;
      r.rho = std::sqrt(std::max(0.0, e.dot(c.ldlt().solve(e))) / 2.0);
      if (mo.train) rho_m.push_back(r.rho);
      const int split = mo.train ? 0 : 1;
      sum[split] += r.residual_si.squaredNorm();
      ++count[split];
    }
    for (size_t k = 0; k < n_static && n_motion + k < fit.residuals.size(); ++k) {
      const StaticObservation& s = data.statics[k];
      const Eigen::Matrix3d& mean_cov = noise.mean_cov[k];
      PoseResidual& r = fit.residuals[n_motion + k];
      r.residual_si = j.gyro.Correct(s.mean[1]);
      r.residual = kDegPerRad * r.residual_si;
      const Eigen::Matrix3d c =
          s.train ? mean_cov : Eigen::Matrix3d(mean_cov + fit.covariance.block<3, 3>(kBx, kBx));
      r.rho = (Whitener(c) * (s.mean[1] - j.gyro.b)).norm() / std::sqrt(3.0);
      if (s.train) rho_s.push_back(r.rho);
    }
    const double scale_m = ResidualScale(o.robust, rho_m, 2);
    const double scale_s = ResidualScale(o.robust, rho_s, 3);
    fit.residual_scale = scale_m;
    fit.outliers.clear();
    for (size_t i = 0; i < fit.residuals.size(); ++i) {
      PoseResidual& r = fit.residuals[i];
      r.outlier = r.rho > o.robust.outlier_threshold_sigma * (i < n_motion ? scale_m : scale_s);
      if (r.outlier &&
          std::find(fit.outliers.begin(), fit.outliers.end(), r.pose) == fit.outliers.end()) {
        fit.outliers.push_back(r.pose);
      }
    }
    std::sort(fit.outliers.begin(), fit.outliers.end());
    fit.rms_train_si = rms(sum[0], count[0]);
    fit.rms_test_si = rms(sum[1], count[1]);
    fit.rms_train = kDegPerRad * fit.rms_train_si;
    fit.rms_test = kDegPerRad * fit.rms_test_si;
  }
}

}  // namespace

ReferenceFreeBound ReferenceFreeCramerRao(const SensorParams& accel, const SensorParams& gyro,
                                          const ReferenceFreeData& data,
                                          const std::vector<Eigen::Vector3d>& up,
                                          const std::array<Eigen::Matrix3d, 2>& sample_cov) {
  const auto& free = AccelGaugeFree();
  const double g = data.gravity_mps2;
  const size_t n_static = data.statics.size();
  // Statics whose attitude enters: training statics and motion end points.
  std::vector<int> att(n_static, -1);
  int n_att = 0;
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) att[k] = n_att++;
  }
  for (const auto& m : data.motions) {
    if (!m.train) continue;
    for (int k : {m.from, m.to}) {
      if (att[static_cast<size_t>(k)] < 0) att[static_cast<size_t>(k)] = n_att++;
    }
  }
  const int n_theta = kNumAccelFree + kNumParams;
  const int n_cols = n_theta + 2 * n_att;
  int n_train_static = 0, n_train_motion = 0;
  for (const auto& s : data.statics) n_train_static += s.train ? 1 : 0;
  for (const auto& m : data.motions) n_train_motion += m.train ? 1 : 0;
  const int n_rows = 3 * n_att + 3 * n_train_static + 2 * n_train_motion;
  Eigen::MatrixXd j = Eigen::MatrixXd::Zero(n_rows, n_cols);
  std::vector<Eigen::Matrix<double, 3, 2>> basis(n_static);
  for (size_t k = 0; k < n_static; ++k) basis[k] = TangentBasis(up[k]);
  int row = 0;
  // Accelerometer means: y = Predict(g u_k).
  std::vector<int> accel_train_rows;
  for (size_t k = 0; k < n_static; ++k) {
    if (att[k] < 0) continue;
    const double n = static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
    const Eigen::Matrix3d w = Whitener(sample_cov[0] / n);
    ParamJacobian j_theta;
    Eigen::Matrix3d j_true;
    accel.Predict(g * up[k], &j_theta, &j_true);
    for (int i = 0; i < kNumAccelFree; ++i) {
      j.block<3, 1>(row, i) = w * j_theta.col(free[static_cast<size_t>(i)]);
    }
    j.block<3, 2>(row, n_theta + 2 * att[k]) = w * j_true * (g * basis[k]);
    if (data.statics[k].train) accel_train_rows.push_back(row);
    row += 3;
  }
  const int accel_rows_end = row;
  // Gyroscope static means: y = b.
  for (size_t k = 0; k < n_static; ++k) {
    if (!data.statics[k].train) continue;
    const double n = static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
    j.block<3, 3>(row, kNumAccelFree + kBx) = Whitener(sample_cov[1] / n);
    row += 3;
  }
  // Motions: B_b^T (R^T u_a - u_b), gyro noise only (the accelerometer's
  // direction noise is in its own rows).
  for (const auto& m : data.motions) {
    if (!m.train) continue;
    const IntegratedRotation ir = IntegrateRotation(gyro, m.intervals, true, &sample_cov[1]);
    const size_t a = static_cast<size_t>(m.from), b = static_cast<size_t>(m.to);
    const Eigen::Vector3d w = ir.R.transpose() * up[a];
    const Eigen::Matrix3d sw = Skew(w);
    const Eigen::Matrix2d cov =
        basis[b].transpose() * sw * ir.noise_cov * sw.transpose() * basis[b];
    Eigen::LLT<Eigen::Matrix2d> llt(cov);
    const Eigen::Matrix2d wh = llt.matrixL().solve(Eigen::Matrix2d::Identity());
    j.block<2, kNumParams>(row, kNumAccelFree) = wh * basis[b].transpose() * sw * ir.J_phi_theta;
    j.block<2, 2>(row, n_theta + 2 * att[a]) +=
        wh * basis[b].transpose() * ir.R.transpose() * basis[a];
    j.block<2, 2>(row, n_theta + 2 * att[b]) -= wh;
    row += 2;
  }

  // The same rows with the test statics' accelerometer means reduced to
  // their direction: in whitened output space the direction of c = T inv(K)
  // (y - b) does not see a change of y - b along itself, so that component
  // (v = W (y - b)) is removed from the rows.
  Eigen::MatrixXd j_split = j;
  {
    int r0 = 0;
    for (size_t k = 0; k < n_static; ++k) {
      if (att[k] < 0) continue;
      if (!data.statics[k].train) {
        const double n = static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
        const Eigen::Vector3d v =
            Whitener(sample_cov[0] / n) * (accel.Predict(g * up[k]) - accel.b);
        const Eigen::Matrix<double, 3, 2> q = TangentBasis(v.normalized());
        const Eigen::MatrixXd rows = j.middleRows(r0, 3);
        j_split.middleRows(r0, 3).setZero();
        j_split.middleRows(r0, 2) = q.transpose() * rows;
      }
      r0 += 3;
    }
  }

  auto schur = [&](const Eigen::MatrixXd& jj, int n_keep) {
    const Eigen::MatrixXd f = jj.transpose() * jj;
    const Eigen::MatrixXd f_tt = f.topLeftCorner(n_keep, n_keep);
    const Eigen::MatrixXd f_tp = f.topRightCorner(n_keep, f.cols() - n_keep);
    const Eigen::MatrixXd f_pp = f.bottomRightCorner(f.cols() - n_keep, f.cols() - n_keep);
    return Eigen::MatrixXd(f_tt - f_tp * f_pp.ldlt().solve(f_tp.transpose()));
  };

  ReferenceFreeBound bound;
  // Accelerometer only: its training rows, the accel and attitude columns of
  // the training statics.
  {
    std::vector<int> cols;
    for (int i = 0; i < kNumAccelFree; ++i) cols.push_back(i);
    for (size_t k = 0; k < n_static; ++k) {
      if (data.statics[k].train) {
        cols.push_back(n_theta + 2 * att[k]);
        cols.push_back(n_theta + 2 * att[k] + 1);
      }
    }
    Eigen::MatrixXd ja(3 * accel_train_rows.size(), cols.size());
    for (size_t r = 0; r < accel_train_rows.size(); ++r) {
      for (size_t c = 0; c < cols.size(); ++c) {
        ja.block<3, 1>(3 * static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)) =
            j.block<3, 1>(accel_train_rows[r], cols[c]);
      }
    }
    bound.accel = Embed(SymmetricInverse(schur(ja, kNumAccelFree)), free);
  }
  (void)accel_rows_end;
  const Eigen::MatrixXd joint = SymmetricInverse(schur(j, n_theta));
  bound.accel_joint = Embed(joint.topLeftCorner(kNumAccelFree, kNumAccelFree), free);
  bound.gyro = joint.bottomRightCorner(kNumParams, kNumParams);
  const Eigen::MatrixXd split = SymmetricInverse(schur(j_split, n_theta));
  bound.accel_joint_split = Embed(split.topLeftCorner(kNumAccelFree, kNumAccelFree), free);
  bound.gyro_joint_split = split.bottomRightCorner(kNumParams, kNumParams);
  return bound;
}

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
    gyro.crb_noise = crb_sample_cov[1] ? "profile" : "pooled";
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
    fit.crb_noise = crb_sample_cov[s] ? "profile" : "pooled";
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
