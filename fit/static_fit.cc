#include "fit/static_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "fit/fit_util.h"
#include "fit/g_sensitivity.h"
#include "fit/lever_arm.h"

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


// Covariance of a pose mean (MeanCovariance).
Eigen::Matrix3d PoseMeanCovariance(const StaticFitOptions& options, const Eigen::Matrix3d& pooled,
                                   const PoseObservation& p) {
  return MeanCovariance(options, pooled, p.sample_cov, p.n_samples);
}

// The training poses, their whiteners and robust weights.
struct StaticProblem {
  std::vector<const PoseObservation*> train;
  std::vector<Eigen::Matrix3d> whiten;
  std::vector<double> weight;
  // Whitened residual W_i (y_i - K inv(T) s_i - b) of training pose i.
  Eigen::Vector3d Residual(const SensorParams& p, size_t i) const {
    return whiten[i] * (train[i]->mean - p.Predict(train[i]->s_true_si));
  }
};

// Whitened, weighted residuals sqrt(w_i) W_i (y_i - K inv(T) s_i - b) and
// their dense Jacobian.
LeastSquaresProblem StaticLeastSquares(const StaticProblem& sp) {
  LeastSquaresProblem problem;
  problem.num_params = kNumParams;
  problem.num_residuals = static_cast<int>(3 * sp.train.size());
  for (int r = 0; r < problem.num_residuals; ++r) {
    for (int c = 0; c < kNumParams; ++c) {
      problem.jac_rows.push_back(r);
      problem.jac_cols.push_back(c);
    }
  }
  problem.evaluate = [&sp](const double* x, double* r, double* jac) {
    const SensorParams p = SensorParams::FromVector(Eigen::Map<const ParamVector>(x));
    for (size_t i = 0; i < sp.train.size(); ++i) {
      ParamJacobian j;
      const Eigen::Vector3d pred = p.Predict(sp.train[i]->s_true_si, jac ? &j : nullptr);
      const double s = std::sqrt(sp.weight[i]);
      Eigen::Map<Eigen::Vector3d>(r + 3 * i) = s * sp.whiten[i] * (sp.train[i]->mean - pred);
      if (jac) {
        const Eigen::Matrix<double, 3, kNumParams> wj = -s * sp.whiten[i] * j;
        for (int row = 0; row < 3; ++row) {
          for (int c = 0; c < kNumParams; ++c) jac[(3 * i + row) * kNumParams + c] = wj(row, c);
        }
      }
    }
    return true;
  };
  return problem;
}

// The IRLS passes, each from the weighted closed-form solve; returns the
// passes run and the estimate in *x.
int SolveStatic(const StaticFitOptions& options, Sensor sensor,
                const std::optional<SensorParams>& nominal, StaticProblem* sp,
                std::vector<double>* x, SolverSummary* solver) {
  LeastSquaresProblem problem = StaticLeastSquares(*sp);
  const bool robust = options.robust.type != RobustLossOptions::Type::kNone;
  const int max_passes = robust ? std::max(1, options.robust.max_iterations) : 1;
  std::vector<size_t> all(sp->train.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = i;
  int passes = 0, total_iterations = 0, checked = 0;
  for (int pass = 0; pass < max_passes; ++pass) {
    // Closed-form start: the weighted linear solve is the unbounded optimum.
    SensorParams start;
    if (!LinearStart(sp->train, sp->whiten, sp->weight, &start)) {
      throw Error(
          ErrorKind::kNumerical,
          std::string(SensorName(sensor)) + ": the linear solve gives a singular scale matrix",
          "check that the log's sensor columns are not constant");
    }
    const ParamVector theta0 = start.ToVector();
    x->assign(theta0.data(), theta0.data() + kNumParams);
    SetBounds(AllParams(), nominal, options, options.bias_bound_si, &problem, x);
    SolverOptions solver_options = options.solver;
    solver_options.start_is_near_optimum = true;
    solver_options.check_derivatives = options.solver.check_derivatives && pass == 0;
    *solver = SolveLeastSquares(solver_options, problem, x);
    if (pass == 0) checked = solver->derivative_check_errors;
    total_iterations += solver->iterations;
    ++passes;
    if (!robust) break;
    const SensorParams est = SensorParams::FromVector(Eigen::Map<const ParamVector>(x->data()));
    std::vector<double> rho(sp->train.size());
    for (size_t i = 0; i < sp->train.size(); ++i) {
      rho[i] = sp->Residual(est, i).norm() / std::sqrt(3.0);
    }
    if (Reweight(options.robust, rho, 3, all, &sp->weight) <= options.robust.weight_tolerance) {
      break;
    }
  }
  solver->iterations = total_iterations;
  solver->derivative_check_errors = checked;
  return passes;
}

// Leave-one-out prediction errors of the training poses, in closed form.
// For the affine model (which (K, alpha, b) reparametrises one to one) the
// fit without pose i predicts it with the error d_i = (I - G_i C_i^-1)^-1 r_i
// (output units), r_i = y_i - f_i(theta) the full fit's residual, C_i the
// covariance of the pose mean and G_i = J_i Cov J_i^T that of the fitted
// value; d_i's covariance under the model is C_i (I - C_i^-1 G_i)^-1. Both are
// taken to SI through the linear part of the inverse model, inv(M). Not
// computed (rms_cv stays -1) when a training pose is indispensable.
class LeaveOneOut {
 public:
  void Add(const Eigen::Matrix3d& inv_m, const Eigen::Matrix3d& c, const Eigen::Matrix3d& g,
           const Eigen::Vector3d& r) {
    const Eigen::Matrix3d c_inv = c.inverse();
    // A pose the others cannot predict (leverage 1 along some direction: the
    // only one that determines a parameter) has no leave-one-out error.
    const Eigen::Matrix3d keep = Eigen::Matrix3d::Identity() - g * c_inv;
    if (!(std::abs(keep.determinant()) > 1e-9)) {
      undefined_ = true;
      return;
    }
    const Eigen::Matrix3d b = keep.inverse();
    const Eigen::Matrix3d cov_d = c * (Eigen::Matrix3d::Identity() - c_inv * g).inverse();
    sum_sq_ += (inv_m * b * r).squaredNorm();
    expected_ += (inv_m * cov_d * inv_m.transpose()).trace();
    ++n_;
  }
  // fit->rms_cv_si and rms_cv_expected_si (per-axis RMS) and, times to_unit,
  // rms_cv and rms_cv_expected.
  void Set(double to_unit, SensorFit* fit) const {
    if (n_ == 0 || undefined_) return;
    fit->rms_cv_si = std::sqrt(sum_sq_ / (3.0 * n_));
    fit->rms_cv_expected_si = std::sqrt(expected_ / (3.0 * n_));
    fit->rms_cv = to_unit * fit->rms_cv_si;
    fit->rms_cv_expected = to_unit * fit->rms_cv_expected_si;
  }

 private:
  double sum_sq_ = 0, expected_ = 0;
  int n_ = 0;
  bool undefined_ = false;
};

// Per-pose residuals, their RMS and outliers at the estimate (the
// covariance set), and the leave-one-out errors.
// `cov` is the covariance of all fitted parameters (PoseJacobian's columns:
// 12, with the lever arm's 3 and K_g's 9 when fit->lever_arm and
// fit->g_sensitivity are estimated). The uncalibrated model `raw` sees the
// measured means (K_g f added back).
void StaticResiduals(const StaticFitOptions& options, const std::vector<PoseObservation>& poses,
                     const StaticProblem& sp, const Eigen::Matrix3d& pooled,
                     const SensorParams& est, const SensorParams& raw, double to_phys,
                     const Eigen::MatrixXd& cov, SensorFit* fit) {
  const bool with_lever = fit->lever_arm.use == LeverArmUse::kEstimated;
  const bool with_gs = fit->g_sensitivity.use == GSensitivityUse::kEstimated;
  std::vector<double> train_rho;
  for (size_t i = 0; i < sp.train.size(); ++i) {
    train_rho.push_back(sp.Residual(est, i).norm() / std::sqrt(3.0));
  }
  fit->residual_scale = ResidualScale(options.robust, train_rho, 3);
  SplitRms rms(3);  // per-axis RMS over the poses of each split
  LeaveOneOut cv;
  const Eigen::Matrix3d inv_m = est.M().inverse();
  size_t train_index = 0;
  for (const auto& p : poses) {
    PoseResidual r;
    r.pose = p.pose;
    r.train = p.train;
    r.kind = "pose";
    r.unit = fit->residual_unit;
    r.residual_si = est.Correct(p.mean) - p.s_true_si;
    r.raw_residual_si = raw.Correct(p.mean + fit->g_sensitivity.k_g * p.force_si) - p.s_true_si;
    r.residual = to_phys * r.residual_si;
    r.raw_residual = to_phys * r.raw_residual_si;
    const Eigen::Matrix<double, 3, Eigen::Dynamic> j = PoseJacobian(est, p, with_lever, with_gs);
    const Eigen::Vector3d pred = est.Predict(p.s_true_si);
    const Eigen::Matrix3d g = j * cov * j.transpose();
    Eigen::Matrix3d c = PoseMeanCovariance(options, pooled, p);
    if (p.train) {
      cv.Add(inv_m, c, g, p.mean - pred);
    } else {
      c += g;
    }
    r.rho = (Whitener(c) * (p.mean - pred)).norm() / std::sqrt(3.0);
    r.weight = p.train ? sp.weight[train_index++] : 0.0;
    r.outlier = r.rho > options.robust.outlier_threshold_sigma * fit->residual_scale;
    if (r.outlier) fit->outliers.push_back(p.pose);
    rms.Add(p.train, r.residual_si.squaredNorm(), r.raw_residual_si.squaredNorm());
    fit->residuals.push_back(r);
  }
  rms.SetCalibrated(to_phys, fit);
  rms.SetRaw(to_phys, fit);
  cv.Set(to_phys, fit);
}

}  // namespace

ParamMatrix CramerRaoBound(const SensorParams& params, const std::vector<PoseObservation>& poses,
                           const Eigen::Matrix3d& sample_cov, bool with_lever_arm,
                           bool with_g_sensitivity) {
  const Eigen::Matrix3d info = sample_cov.inverse();
  const int n = FittedParamCount(with_lever_arm, with_g_sensitivity);
  Eigen::MatrixXd fisher = Eigen::MatrixXd::Zero(n, n);
  for (const auto& p : poses) {
    if (!p.train) continue;
    const Eigen::Matrix<double, 3, Eigen::Dynamic> j =
        PoseJacobian(params, p, with_lever_arm, with_g_sensitivity);
    fisher += static_cast<double>(p.n_samples) * j.transpose() * info * j;
  }
  const Eigen::MatrixXd cov = fisher.ldlt().solve(Eigen::MatrixXd::Identity(n, n));
  return cov.topLeftCorner<kNumParams, kNumParams>();
}

namespace {

// The poses `use` fits: the spinning ones left out when excluded.
std::vector<PoseObservation> PosesToFit(LeverArmUse use, const std::vector<PoseObservation>& in) {
  if (use != LeverArmUse::kExcluded) return in;
  std::vector<PoseObservation> out;
  for (const PoseObservation& p : in) {
    if (!p.Spinning()) out.push_back(p);
  }
  return out;
}

// The lever arm (when estimated) jointly with (M, b) from the closed-form
// start; each pose's input then includes its centripetal specific force.
LeverArmFit FitLeverArm(LeverArmUse use, Sensor sensor, const std::vector<PoseObservation>& input,
                        StaticProblem* sp, std::vector<PoseObservation>* poses) {
  LeverArmFit lever;
  lever.use = use;
  for (const PoseObservation& p : input) lever.spinning_poses += p.Spinning() ? 1 : 0;
  if (use != LeverArmUse::kEstimated) return lever;
  SensorParams start;
  if (!LinearStart(sp->train, sp->whiten, sp->weight, &start)) {
    throw Error(ErrorKind::kNumerical,
                std::string(SensorName(sensor)) + ": the linear solve gives a singular scale matrix",
                "check that the log's sensor columns are not constant");
  }
  lever.r_m = EstimateLeverArm(sp->train, sp->whiten, start.M(), start.b);
  for (PoseObservation& p : *poses) p.s_true_si += p.lever * lever.r_m;
  return lever;
}

// K_g (when estimated) jointly with (M, b) and the lever arm's specific
// force; each pose mean then has K_g f taken off.
GSensitivityFit FitGSensitivity(GSensitivityUse use, const StaticProblem& sp,
                                std::vector<PoseObservation>* poses) {
  GSensitivityFit g;
  g.use = use;
  if (use != GSensitivityUse::kEstimated) return g;
  g.k_g = EstimateGSensitivity(sp.train, sp.whiten);
  for (PoseObservation& p : *poses) p.mean -= g.k_g * p.force_si;
  return g;
}

}  // namespace

StaticFitResult FitStaticSensor(const StaticFitOptions& options, Sensor sensor,
                                const std::vector<PoseObservation>& input,
                                const std::optional<SensorParams>& nominal,
                                const std::optional<Eigen::Matrix3d>& crb_sample_cov) {
  const LeverArmUse use = ChooseLeverArm(options.lever_arm, input);
  StaticFitResult result;
  result.poses = PosesToFit(use, input);
  std::vector<PoseObservation>& poses = result.poses;
  StaticProblem sp;
  sp.train = TrainingPoses(poses);
  CheckObservability(sensor, sp.train, nominal.value_or(SensorParams{}), options);
  const Eigen::Matrix3d pooled = Floored(PooledOf(poses), options.variance_floor);
  for (const auto* p : sp.train) sp.whiten.push_back(Whitener(PoseMeanCovariance(options, pooled, *p)));
  sp.weight.assign(sp.train.size(), 1.0);
  LeverArmFit lever = FitLeverArm(use, sensor, input, &sp, &poses);
  const bool with_lever = use == LeverArmUse::kEstimated;
  GSensitivityFit gsens =
      FitGSensitivity(ChooseGSensitivity(options.g_sensitivity, poses), sp, &poses);
  const bool with_gs = gsens.use == GSensitivityUse::kEstimated;
  const int n = FittedParamCount(with_lever, with_gs);

  std::vector<double> x(kNumParams);
  const int passes = SolveStatic(options, sensor, nominal, &sp, &x, &result.solver);
  const SensorParams est = SensorParams::FromVector(Eigen::Map<const ParamVector>(x.data()));

  // Covariance: inverse of J^T J of the weighted, whitened residuals.
  Eigen::MatrixXd fisher = Eigen::MatrixXd::Zero(n, n);
  double cost = 0;
  for (size_t i = 0; i < sp.train.size(); ++i) {
    const Eigen::Matrix<double, 3, Eigen::Dynamic> wj =
        sp.whiten[i] * PoseJacobian(est, *sp.train[i], with_lever, with_gs);
    fisher += sp.weight[i] * wj.transpose() * wj;
    cost += sp.Residual(est, i).squaredNorm() * sp.weight[i];
  }
  // Observability at the solution (catches degeneracies the affine test
  // cannot see, e.g. bounds pushing the estimate to a singular point).
  const std::string undetermined =
      UnobservableParams(est, sp.train, options.observability_threshold);
  if (!undetermined.empty()) {
    throw Error(ErrorKind::kNumerical,
                std::string(SensorName(sensor)) + ": parameters " + undetermined +
                    " are not determined by the training poses",
                "add poses with inputs along more directions");
  }
  const Eigen::MatrixXd cov = fisher.ldlt().solve(Eigen::MatrixXd::Identity(n, n));

  SensorFit& fit = result.fit;
  SetSolverFields(result.solver, options.robust, passes, &fit);
  fit.cost = cost;
  fit.params = est.ToVector();
  fit.covariance = cov.topLeftCorner<kNumParams, kNumParams>();
  if (with_lever) lever.covariance = cov.block<3, 3>(kNumParams, kNumParams);
  if (with_gs) gsens.covariance = cov.bottomRightCorner<kNumGSensitivity, kNumGSensitivity>();
  fit.lever_arm = lever;
  fit.g_sensitivity = gsens;
  fit.crb =
      CramerRaoBound(est, poses, crb_sample_cov ? *crb_sample_cov : pooled, with_lever, with_gs);
  fit.crb_noise = CrbNoiseSource(crb_sample_cov.has_value());
  FinishUncertainty(&fit);
  result.chi2 = fit.cost;
  result.dof = static_cast<int>(3 * sp.train.size()) - n;
  fit.dof = result.dof;
  const bool accel = sensor == Sensor::kAccel;
  fit.residual_unit = accel ? "mg" : "deg/s";
  StaticResiduals(options, poses, sp, pooled, est, UncalibratedModel(nominal, est),
                  accel ? kMilliGPerMps2 : kDegPerRad, cov, &fit);
  return result;
}

}  // namespace chambercal
