#include "fit/static_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "fit/fit_util.h"

namespace chambercal {

using namespace fit_internal;

namespace {

std::vector<const PoseObservation*> TrainingPoses(const std::vector<PoseObservation>& poses) {
  std::vector<const PoseObservation*> out;
  for (const auto& p : poses) {
    if (p.train) out.push_back(&p);
  }
  return out;
}

Eigen::Matrix3d PooledOf(const std::vector<PoseObservation>& poses) {
  std::vector<Eigen::Matrix3d> covs;
  std::vector<long long> ns;
  for (const auto& p : poses) {
    covs.push_back(p.sample_cov);
    ns.push_back(p.n_samples);
  }
  return PooledCovariance(covs, ns);
}

std::vector<int> AllParams() {
  std::vector<int> all(kNumParams);
  for (int i = 0; i < kNumParams; ++i) all[i] = i;
  return all;
}

// Names of the parameters in the (near) null space of the scaled Fisher
// information at `params` (identity noise): the combinations the poses do not
// determine. Empty when all 12 are determined.
std::string UnobservableParams(const SensorParams& params,
                               const std::vector<const PoseObservation*>& train, double threshold) {
  ParamMatrix fisher = ParamMatrix::Zero();
  for (const auto* p : train) {
    ParamJacobian j;
    params.Predict(p->s_true_si, &j);
    fisher += j.transpose() * j;
  }
  return UndeterminedParams(fisher, AllParams(), threshold);
}

// Refuses pose sets that cannot determine the 12 parameters. The affine model
// y = M s + b is identifiable iff the vectors [s_i; 1] span R^4; the error
// names the undetermined parameters and the direction the poses lack.
void CheckObservability(Sensor sensor, const std::vector<const PoseObservation*>& train,
                        const SensorParams& nominal, const StaticFitOptions& options) {
  const std::string sname = SensorName(sensor);
  const char* what = sensor == Sensor::kAccel ? "up vectors" : "rate-table rates";
  const char* input = sensor == Sensor::kAccel ? "up vector" : "rate";
  if (train.size() < 4) {
    throw Error(ErrorKind::kNumerical,
                sname + ": " + std::to_string(train.size()) +
                    " training poses cannot determine 12 parameters (at least 4 whose " + what +
                    " are not in one plane are needed)",
                "add poses to the plan or choose another train/test split");
  }
  Eigen::MatrixXd a(static_cast<Eigen::Index>(train.size()), 4);
  for (size_t i = 0; i < train.size(); ++i) {
    a.row(static_cast<Eigen::Index>(i)) << train[i]->s_true_si.transpose(), 1.0;
  }
  // Scale the columns so that the test does not depend on units.
  Eigen::Vector4d col_scale = a.colwise().norm().transpose();
  for (int c = 0; c < 4; ++c) {
    if (!(col_scale[c] > 0)) col_scale[c] = 1;  // an all-zero column is already degenerate
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(a * col_scale.cwiseInverse().asDiagonal(),
                                        Eigen::ComputeFullV);
  const Eigen::Vector4d sv = svd.singularValues();
  if (sv[3] > std::sqrt(options.observability_threshold) * sv[0]) return;
  const Eigen::Vector4d null = col_scale.cwiseInverse().asDiagonal() * svd.matrixV().col(3);
  const std::string names = UnobservableParams(nominal, train, options.observability_threshold);
  Eigen::Vector3d dir = null.head<3>();
  if (dir.norm() < 1e-12 * null.norm()) {
    throw Error(ErrorKind::kNumerical,
                sname + ": all training poses have the same " + input + ", so " + names +
                    " are not determined",
                std::string("add poses with different ") + what);
  }
  dir.normalize();
  throw Error(
      ErrorKind::kNumerical,
      sname + ": the training " + what + " lie in one plane (normal " + DirectionText(dir) +
          "), so " + names + " are not determined",
      std::string("add poses whose ") + input + " has a component along " + DirectionText(dir));
}

// Weighted closed-form solve for x = [vec(M); b], y_i = (s_i^T (x) I3) vec(M) + b.
bool LinearStart(const std::vector<const PoseObservation*>& train,
                 const std::vector<Eigen::Matrix3d>& whiten, const std::vector<double>& weight,
                 SensorParams* out) {
  Eigen::Matrix<double, 12, 12> ata = Eigen::Matrix<double, 12, 12>::Zero();
  Eigen::Matrix<double, 12, 1> atb = Eigen::Matrix<double, 12, 1>::Zero();
  for (size_t i = 0; i < train.size(); ++i) {
    Eigen::Matrix<double, 3, 12> a = Eigen::Matrix<double, 3, 12>::Zero();
    for (int c = 0; c < 3; ++c) {
      a.block<3, 3>(0, 3 * c) = train[i]->s_true_si[c] * Eigen::Matrix3d::Identity();
    }
    a.block<3, 3>(0, 9).setIdentity();
    const Eigen::Matrix<double, 3, 12> wa = whiten[i] * a;
    ata += weight[i] * wa.transpose() * wa;
    atb += weight[i] * wa.transpose() * (whiten[i] * train[i]->mean);
  }
  const Eigen::Matrix<double, 12, 1> lin = ata.ldlt().solve(atb);
  Eigen::Matrix3d m;
  for (int c = 0; c < 3; ++c) m.col(c) = lin.segment<3>(3 * c);
  return SensorParams::FromAffine(m, lin.segment<3>(9), out);
}

}  // namespace

ParamMatrix CramerRaoBound(const SensorParams& params, const std::vector<PoseObservation>& poses,
                           const Eigen::Matrix3d& sample_cov) {
  const Eigen::Matrix3d info = sample_cov.inverse();
  ParamMatrix fisher = ParamMatrix::Zero();
  for (const auto& p : poses) {
    if (!p.train) continue;
    ParamJacobian j;
    params.Predict(p.s_true_si, &j);
    fisher += static_cast<double>(p.n_samples) * j.transpose() * info * j;
  }
  return fisher.ldlt().solve(ParamMatrix::Identity());
}

StaticFitResult FitStaticSensor(const StaticFitOptions& options, Sensor sensor,
                                const std::vector<PoseObservation>& poses,
                                const std::optional<SensorParams>& nominal,
                                const std::optional<Eigen::Matrix3d>& crb_sample_cov) {
  const auto train = TrainingPoses(poses);
  CheckObservability(sensor, train, nominal.value_or(SensorParams{}), options);

  // Covariance of each pose mean and its whitener.
  const Eigen::Matrix3d pooled = Floored(PooledOf(poses), options.variance_floor);
  auto mean_cov = [&](const PoseObservation& p) {
    const Eigen::Matrix3d sample = options.weighting == StaticFitOptions::Weighting::kPooled
                                       ? pooled
                                       : Floored(p.sample_cov, options.variance_floor);
    return Eigen::Matrix3d(sample / static_cast<double>(std::max<long long>(1, p.n_samples)));
  };
  std::vector<Eigen::Matrix3d> whiten(train.size());
  for (size_t i = 0; i < train.size(); ++i) whiten[i] = Whitener(mean_cov(*train[i]));

  // Problem: whitened, weighted residuals sqrt(w_i) W_i (y_i - K inv(T) s_i - b).
  LeastSquaresProblem problem;
  problem.num_params = kNumParams;
  problem.num_residuals = static_cast<int>(3 * train.size());
  for (int r = 0; r < problem.num_residuals; ++r) {
    for (int c = 0; c < kNumParams; ++c) {
      problem.jac_rows.push_back(r);
      problem.jac_cols.push_back(c);
    }
  }
  problem.lower.assign(kNumParams, -kInfiniteBound);
  problem.upper.assign(kNumParams, kInfiniteBound);
  for (int i = 0; i < 6; ++i) {
    problem.lower[kAlphaXY + i] = -options.max_alpha_rad;
    problem.upper[kAlphaXY + i] = options.max_alpha_rad;
  }
  if (nominal) {
    for (int i = 0; i < 3; ++i) {
      const double k = nominal->k[i], d = options.sensitivity_bound_fraction * std::abs(k);
      problem.lower[kKx + i] = k - d;
      problem.upper[kKx + i] = k + d;
      if (options.bias_bound_si > 0) {
        const double db = options.bias_bound_si * std::abs(k);
        problem.lower[kBx + i] = nominal->b[i] - db;
        problem.upper[kBx + i] = nominal->b[i] + db;
      }
    }
  }
  std::vector<double> weight(train.size(), 1.0);
  problem.evaluate = [&](const double* x, double* r, double* jac) {
    const SensorParams p = SensorParams::FromVector(Eigen::Map<const ParamVector>(x));
    for (size_t i = 0; i < train.size(); ++i) {
      ParamJacobian j;
      const Eigen::Vector3d pred = p.Predict(train[i]->s_true_si, jac ? &j : nullptr);
      const double s = std::sqrt(weight[i]);
      Eigen::Map<Eigen::Vector3d>(r + 3 * i) = s * whiten[i] * (train[i]->mean - pred);
      if (jac) {
        const Eigen::Matrix<double, 3, kNumParams> wj = -s * whiten[i] * j;
        for (int row = 0; row < 3; ++row) {
          for (int c = 0; c < kNumParams; ++c) jac[(3 * i + row) * kNumParams + c] = wj(row, c);
        }
      }
    }
    return true;
  };

  StaticFitResult result;
  const bool robust = options.robust.type != RobustLossOptions::Type::kNone;
  const int max_passes = robust ? std::max(1, options.robust.max_iterations) : 1;
  int passes = 0, total_iterations = 0, checked = 0;
  std::vector<double> x(kNumParams);
  for (int pass = 0; pass < max_passes; ++pass) {
    // Closed-form start: the weighted linear solve is the unbounded optimum.
    SensorParams start;
    if (!LinearStart(train, whiten, weight, &start)) {
      throw Error(
          ErrorKind::kNumerical,
          std::string(SensorName(sensor)) + ": the linear solve gives a singular scale matrix",
          "check that the log's sensor columns are not constant");
    }
    const ParamVector theta0 = start.ToVector();
    for (int i = 0; i < kNumParams; ++i) {
      x[i] = std::clamp(theta0[i], problem.lower[i], problem.upper[i]);
    }
    SolverOptions solver_options = options.solver;
    solver_options.start_is_near_optimum = true;
    solver_options.check_derivatives = options.solver.check_derivatives && pass == 0;
    result.solver = SolveLeastSquares(solver_options, problem, &x);
    if (pass == 0) checked = result.solver.derivative_check_errors;
    total_iterations += result.solver.iterations;
    ++passes;
    if (!robust) break;
    const SensorParams est = SensorParams::FromVector(Eigen::Map<const ParamVector>(x.data()));
    double change = 0;
    std::vector<double> rho(train.size());
    for (size_t i = 0; i < train.size(); ++i) {
      rho[i] =
          (whiten[i] * (train[i]->mean - est.Predict(train[i]->s_true_si))).norm() / std::sqrt(3.0);
    }
    const double scale = ResidualScale(options.robust, rho, 3);
    for (size_t i = 0; i < train.size(); ++i) {
      const double w = RobustWeight(options.robust, rho[i] / scale);
      change = std::max(change, std::abs(w - weight[i]));
      weight[i] = w;
    }
    if (change <= options.robust.weight_tolerance) break;
  }
  result.solver.iterations = total_iterations;
  result.solver.derivative_check_errors = checked;
  const SensorParams est = SensorParams::FromVector(Eigen::Map<const ParamVector>(x.data()));

  // Covariance: inverse of J^T J of the weighted, whitened residuals.
  ParamMatrix fisher = ParamMatrix::Zero();
  double cost = 0;
  for (size_t i = 0; i < train.size(); ++i) {
    ParamJacobian j;
    const Eigen::Vector3d pred = est.Predict(train[i]->s_true_si, &j);
    const Eigen::Matrix<double, 3, kNumParams> wj = whiten[i] * j;
    fisher += weight[i] * wj.transpose() * wj;
    cost += weight[i] * (whiten[i] * (train[i]->mean - pred)).squaredNorm();
  }
  // Observability at the solution (catches degeneracies the affine test
  // cannot see, e.g. bounds pushing the estimate to a singular point).
  const std::string undetermined = UnobservableParams(est, train, options.observability_threshold);
  if (!undetermined.empty()) {
    throw Error(ErrorKind::kNumerical,
                std::string(SensorName(sensor)) + ": parameters " + undetermined +
                    " are not determined by the training poses",
                "add poses with inputs along more directions");
  }
  const ParamMatrix cov = fisher.ldlt().solve(ParamMatrix::Identity());

  SensorFit& fit = result.fit;
  fit.status = result.solver.Status();
  fit.converged = result.solver.IsSolutionUsable();
  fit.iterations = result.solver.iterations;
  fit.cost = cost;
  fit.params = est.ToVector();
  fit.covariance = cov;
  fit.crb = CramerRaoBound(est, poses, crb_sample_cov ? *crb_sample_cov : pooled);
  fit.crb_noise = crb_sample_cov ? "profile" : "pooled";
  FinishUncertainty(&fit);
  result.chi2 = fit.cost;
  result.dof = static_cast<int>(3 * train.size()) - kNumParams;
  fit.dof = result.dof;
  const bool accel = sensor == Sensor::kAccel;
  const double to_phys = accel ? kMilliGPerMps2 : kDegPerRad;
  fit.residual_unit = accel ? "mg" : "deg/s";
  fit.robust_loss = RobustLossName(options.robust.type);
  fit.robust_scale_sigma = robust ? options.robust.scale_sigma : 0;
  fit.robust_iterations = passes;

  // Uncalibrated reference model.
  SensorParams raw;
  if (nominal) {
    raw = *nominal;
  } else {
    raw.k = Eigen::Vector3d::Constant(est.k.mean());
  }
  std::vector<double> train_rho;
  for (size_t i = 0; i < train.size(); ++i) {
    train_rho.push_back((whiten[i] * (train[i]->mean - est.Predict(train[i]->s_true_si))).norm() /
                        std::sqrt(3.0));
  }
  fit.residual_scale = ResidualScale(options.robust, train_rho, 3);
  double sum_train = 0, sum_test = 0, raw_train = 0, raw_test = 0;
  int n_train = 0, n_test = 0;
  size_t train_index = 0;
  for (const auto& p : poses) {
    PoseResidual r;
    r.pose = p.pose;
    r.train = p.train;
    r.kind = "pose";
    r.unit = fit.residual_unit;
    r.residual_si = est.Correct(p.mean) - p.s_true_si;
    r.raw_residual_si = raw.Correct(p.mean) - p.s_true_si;
    r.residual = to_phys * r.residual_si;
    r.raw_residual = to_phys * r.raw_residual_si;
    ParamJacobian j;
    const Eigen::Vector3d pred = est.Predict(p.s_true_si, &j);
    Eigen::Matrix3d c = mean_cov(p);
    if (!p.train) c += j * cov * j.transpose();
    r.rho = (Whitener(c) * (p.mean - pred)).norm() / std::sqrt(3.0);
    r.weight = p.train ? weight[train_index++] : 0.0;
    r.outlier = r.rho > options.robust.outlier_threshold_sigma * fit.residual_scale;
    if (r.outlier) fit.outliers.push_back(p.pose);
    if (p.train) {
      sum_train += r.residual_si.squaredNorm();
      raw_train += r.raw_residual_si.squaredNorm();
      ++n_train;
    } else {
      sum_test += r.residual_si.squaredNorm();
      raw_test += r.raw_residual_si.squaredNorm();
      ++n_test;
    }
    fit.residuals.push_back(r);
  }
  // Per-axis RMS over the poses of each split.
  fit.rms_train_si = n_train ? std::sqrt(sum_train / (3 * n_train)) : 0;
  fit.rms_test_si = n_test ? std::sqrt(sum_test / (3 * n_test)) : 0;
  fit.rms_raw_train_si = n_train ? std::sqrt(raw_train / (3 * n_train)) : 0;
  fit.rms_raw_test_si = n_test ? std::sqrt(raw_test / (3 * n_test)) : 0;
  fit.rms_train = to_phys * fit.rms_train_si;
  fit.rms_test = to_phys * fit.rms_test_si;
  fit.rms_raw_train = to_phys * fit.rms_raw_train_si;
  fit.rms_raw_test = to_phys * fit.rms_raw_test_si;
  return result;
}

}  // namespace chambercal
