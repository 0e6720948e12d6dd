#include "fit/static_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {
namespace {

std::vector<const PoseObservation*> TrainingPoses(const std::vector<PoseObservation>& poses) {
  std::vector<const PoseObservation*> out;
  for (const auto& p : poses) {
    if (p.train) out.push_back(&p);
  }
  return out;
}

Eigen::Matrix3d PooledCovariance(const std::vector<PoseObservation>& poses) {
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  double dof = 0;
  for (const auto& p : poses) {
    if (p.n_samples < 2) continue;
    sum += static_cast<double>(p.n_samples - 1) * p.sample_cov;
    dof += static_cast<double>(p.n_samples - 1);
  }
  return dof > 0 ? Eigen::Matrix3d(sum / dof) : Eigen::Matrix3d::Identity();
}

Eigen::Matrix3d Floored(Eigen::Matrix3d c, double floor) {
  for (int i = 0; i < 3; ++i) c(i, i) = std::max(c(i, i), floor);
  return c;
}

// Whitening matrix W with W^T W = inv(cov).
Eigen::Matrix3d Whitener(const Eigen::Matrix3d& cov) {
  Eigen::LLT<Eigen::Matrix3d> llt(cov);
  if (llt.info() != Eigen::Success) {
    return cov.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal();
  }
  return llt.matrixL().solve(Eigen::Matrix3d::Identity());
}

std::string DirectionText(const Eigen::Vector3d& v) {
  std::ostringstream s;
  s.precision(2);
  s << std::fixed << "(" << v[0] << ", " << v[1] << ", " << v[2] << ")";
  return s.str();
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
  const ParamVector d = fisher.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  Eigen::SelfAdjointEigenSolver<ParamMatrix> eig(d.asDiagonal() * fisher * d.asDiagonal());
  const double top = eig.eigenvalues()[kNumParams - 1];
  ParamVector weight = ParamVector::Zero();
  for (int e = 0; e < kNumParams; ++e) {
    if (eig.eigenvalues()[e] >= threshold * top) break;
    weight += eig.eigenvectors().col(e).cwiseAbs2();
  }
  std::string names;
  for (int i = 0; i < kNumParams; ++i) {
    if (weight[i] > 0.05) names += (names.empty() ? "" : ", ") + std::string(ParamNames()[i]);
  }
  return names;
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
  throw Error(ErrorKind::kNumerical,
              sname + ": the training " + what + " lie in one plane (normal " + DirectionText(dir) +
                  "), so " + names + " are not determined",
              std::string("add poses whose ") + input + " has a component along " +
                  DirectionText(dir));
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

  // Covariance of each training pose mean and its whitener.
  const Eigen::Matrix3d pooled = Floored(PooledCovariance(poses), options.variance_floor);
  std::vector<Eigen::Matrix3d> whiten(train.size());
  for (size_t i = 0; i < train.size(); ++i) {
    const Eigen::Matrix3d sample = options.weighting == StaticFitOptions::Weighting::kPooled
                                       ? pooled
                                       : Floored(train[i]->sample_cov, options.variance_floor);
    whiten[i] = Whitener(sample / static_cast<double>(std::max<long long>(1, train[i]->n_samples)));
  }

  // Closed-form start: weighted linear least squares for x = [vec(M); b],
  // y_i = (s_i^T (x) I3) vec(M) + b.
  Eigen::Matrix<double, 12, 12> ata = Eigen::Matrix<double, 12, 12>::Zero();
  Eigen::Matrix<double, 12, 1> atb = Eigen::Matrix<double, 12, 1>::Zero();
  for (size_t i = 0; i < train.size(); ++i) {
    Eigen::Matrix<double, 3, 12> a = Eigen::Matrix<double, 3, 12>::Zero();
    for (int c = 0; c < 3; ++c) a.block<3, 3>(0, 3 * c) = train[i]->s_true_si[c] * Eigen::Matrix3d::Identity();
    a.block<3, 3>(0, 9).setIdentity();
    const Eigen::Matrix<double, 3, 12> wa = whiten[i] * a;
    ata += wa.transpose() * wa;
    atb += wa.transpose() * (whiten[i] * train[i]->mean);
  }
  const Eigen::Matrix<double, 12, 1> lin = ata.ldlt().solve(atb);
  Eigen::Matrix3d m;
  for (int c = 0; c < 3; ++c) m.col(c) = lin.segment<3>(3 * c);
  SensorParams start;
  if (!SensorParams::FromAffine(m, lin.segment<3>(9), &start)) {
    throw Error(ErrorKind::kNumerical,
                std::string(SensorName(sensor)) + ": the linear solve gives a singular scale matrix",
                "check that the log's sensor columns are not constant");
  }

  // Ipopt refinement under bounds.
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
  ParamVector theta0 = start.ToVector();
  for (int i = 0; i < 6; ++i) {
    problem.lower[kAlphaXY + i] = -options.max_alpha_rad;
    problem.upper[kAlphaXY + i] = options.max_alpha_rad;
  }
  if (nominal) {
    for (int i = 0; i < 3; ++i) {
      const double k = nominal->k[i], d = options.sensitivity_bound_fraction * std::abs(k);
      problem.lower[kKx + i] = k - d;
      problem.upper[kKx + i] = k + d;
    }
  }
  for (int i = 0; i < kNumParams; ++i) {
    theta0[i] = std::clamp(theta0[i], problem.lower[i], problem.upper[i]);
  }
  problem.evaluate = [&](const double* x, double* r, double* jac) {
    const SensorParams p = SensorParams::FromVector(Eigen::Map<const ParamVector>(x));
    for (size_t i = 0; i < train.size(); ++i) {
      ParamJacobian j;
      const Eigen::Vector3d pred = p.Predict(train[i]->s_true_si, jac ? &j : nullptr);
      Eigen::Map<Eigen::Vector3d>(r + 3 * i) = whiten[i] * (train[i]->mean - pred);
      if (jac) {
        const Eigen::Matrix<double, 3, kNumParams> wj = -whiten[i] * j;
        for (int row = 0; row < 3; ++row) {
          for (int c = 0; c < kNumParams; ++c) jac[(3 * i + row) * kNumParams + c] = wj(row, c);
        }
      }
    }
    return true;
  };
  std::vector<double> x(theta0.data(), theta0.data() + kNumParams);

  StaticFitResult result;
  SolverOptions solver_options = options.solver;
  solver_options.start_is_near_optimum = true;  // the closed-form solve is the unbounded optimum
  result.solver = SolveLeastSquares(solver_options, problem, &x);
  const SensorParams est = SensorParams::FromVector(Eigen::Map<const ParamVector>(x.data()));

  // Covariance: inverse of J^T J of the whitened residuals at the solution.
  ParamMatrix fisher = ParamMatrix::Zero();
  for (size_t i = 0; i < train.size(); ++i) {
    ParamJacobian j;
    est.Predict(train[i]->s_true_si, &j);
    const Eigen::Matrix<double, 3, kNumParams> wj = whiten[i] * j;
    fisher += wj.transpose() * wj;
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
  fit.cost = 2 * result.solver.final_cost;
  fit.params = est.ToVector();
  fit.covariance = cov;
  fit.crb = CramerRaoBound(est, poses, crb_sample_cov ? *crb_sample_cov : pooled);
  result.chi2 = fit.cost;
  result.dof = static_cast<int>(3 * train.size()) - kNumParams;

  // Uncalibrated reference model.
  SensorParams raw;
  if (nominal) {
    raw = *nominal;
  } else {
    raw.k = Eigen::Vector3d::Constant(est.k.mean());
  }
  double sum_train = 0, sum_test = 0, raw_train = 0, raw_test = 0;
  int n_train = 0, n_test = 0;
  for (const auto& p : poses) {
    PoseResidual r;
    r.pose = p.pose;
    r.train = p.train;
    r.residual_si = est.Correct(p.mean) - p.s_true_si;
    r.raw_residual_si = raw.Correct(p.mean) - p.s_true_si;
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
  return result;
}

}  // namespace chambercal
