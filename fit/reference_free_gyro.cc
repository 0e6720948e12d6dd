// The reference-free gyroscope stage (see fit/reference_free.h): validate the
// motions, find a start point, solve the IRLS passes, then the delta-method
// covariance and the residuals.
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"
#include "fit/fit_util.h"
#include "fit/reference_free.h"
#include "fit/reference_free_internal.h"
#include "fit/robust_loss.h"

namespace chambercal::fit_internal {
namespace {

using MotionJacobian = Eigen::Matrix<double, 2, kNumParams>;

struct MotionWeights {
  Eigen::Matrix<double, 3, 2> basis;  // tangent basis at the end direction
  Eigen::Matrix2d whiten;             // inverse Cholesky factor of the mismatch covariance
};

// Residual layout of the gyroscope problem: 3 rows per training static (b
// columns only), then 2 per training motion (all 12 columns).
struct GyroRows {
  int motion_row0 = 0;  // first motion row
  size_t static_nnz = 0;  // Jacobian entries of the static rows
  int rows = 0;
};

// The gyroscope problem: its training statics and motions, their noise and
// the accelerometer's directions the motions are fitted against.
struct GyroProblem {
  const ReferenceFreeData& data;
  const AccelStage& accel;
  std::vector<size_t> train_static, train_motion;
  Eigen::Matrix3d pooled;                     // per-sample gyroscope noise
  std::vector<Eigen::Matrix3d> whiten_static;  // of each static's gyroscope mean
  std::vector<Eigen::Matrix3d> up_cov;        // accelerometer direction covariance per static
  std::vector<MotionWeights> mw;              // per motion, at the last UpdateMotionWeights
  std::vector<double> w_static, w_motion;     // robust weights

  const Eigen::Vector3d& Up(int k) const { return accel.terms[static_cast<size_t>(k)].u; }

  // Whitened static-mean residual W_k (y_k - b).
  Eigen::Vector3d StaticResidual(const SensorParams& p, size_t k) const {
    return whiten_static[k] * (data.statics[k].mean[1] - p.b);
  }

  // Tangent basis and whitener of every motion's mismatch at `p` (gyroscope
  // noise integrated over the motion and both directions' noise).
  void UpdateMotionWeights(const SensorParams& p) {
    for (size_t m = 0; m < data.motions.size(); ++m) {
      const auto& mo = data.motions[m];
      const IntegratedRotation ir = IntegrateRotation(p, mo.intervals, false, &pooled);
      const Eigen::Vector3d w = ir.R.transpose() * Up(mo.from);
      const Eigen::Matrix3d sw = Skew(w);
      mw[m].basis = TangentBasis(Up(mo.to));
      const Eigen::Matrix3d cov3 = sw * ir.noise_cov * sw.transpose() + up_cov[mo.to] +
                                   ir.R.transpose() * up_cov[mo.from] * ir.R;
      mw[m].whiten = Whitener(Eigen::Matrix2d(mw[m].basis.transpose() * cov3 * mw[m].basis));
    }
  }

  // Whitened mismatch of motion m and its Jacobian (2 x 12); optionally the
  // predicted end direction and the integrated rotation.
  void MotionResidual(const SensorParams& p, size_t m, Eigen::Vector2d* e, MotionJacobian* j,
                      Eigen::Vector3d* w_out = nullptr, Eigen::Matrix3d* r_out = nullptr) const {
    const auto& mo = data.motions[m];
    const IntegratedRotation ir = IntegrateRotation(p, mo.intervals, j != nullptr);
    const Eigen::Vector3d w = ir.R.transpose() * Up(mo.from);
    *e = mw[m].whiten * (mw[m].basis.transpose() * (w - Up(mo.to)));
    if (j) *j = mw[m].whiten * mw[m].basis.transpose() * Skew(w) * ir.J_phi_theta;
    if (w_out) *w_out = w;
    if (r_out) *r_out = ir.R;
  }
};

// Scatter of the calibrated rotation increments of the training motions at
// `p`: its eigenvectors are the axes from the weakest to the strongest.
Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> RotationScatter(const SensorParams& p,
                                                               const ReferenceFreeData& data) {
  Eigen::Matrix3d s = Eigen::Matrix3d::Zero();
  for (const auto& m : data.motions) {
    if (!m.train) continue;
    for (size_t j = 0; j < m.intervals.dt_s.size(); ++j) {
      const Eigen::Vector3d phi = p.Correct(m.intervals.y_mid[j]) * m.intervals.dt_s[j];
      s += phi * phi.transpose();
    }
  }
  return Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(s);
}

// Validates the motions and sets up the problem's lists and noise.
GyroProblem MakeGyroProblem(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                            const ReferenceFreeData& data, const AccelStage& accel) {
  const size_t n_static = data.statics.size();
  GyroProblem gp{data, accel, {}, {}, Eigen::Matrix3d::Zero(), {}, {}, {}, {}, {}};
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) gp.train_static.push_back(k);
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
    if (mo.train) gp.train_motion.push_back(m);
  }
  if (static_cast<int>(gp.train_motion.size()) < options.min_motions) {
    throw Error(ErrorKind::kNumerical,
                "gyro: " + std::to_string(gp.train_motion.size()) +
                    " training motions between static poses cannot determine the 12 "
                    "reference-free parameters (k_x, k_y, k_z, alpha_*; b comes from the static "
                    "poses)",
                "record at least " + std::to_string(options.min_motions) +
                    " motions between static poses (about all three axes), or train on all of "
                    "them (--split all)");
  }
  if (gp.train_static.empty()) {
    throw Error(ErrorKind::kNumerical, "gyro: no training static pose determines the bias",
                "train on static poses too");
  }
  // Noise of single gyroscope samples and of the static means; the
  // accelerometer's direction covariance per static.
  const StaticNoise noise = NoiseAtStatics(o, data, 1);
  gp.pooled = noise.pooled;
  gp.whiten_static.resize(n_static);
  for (size_t k = 0; k < n_static; ++k) gp.whiten_static[k] = Whitener(noise.mean_cov[k]);
  gp.up_cov.resize(n_static);
  for (size_t k = 0; k < n_static; ++k) {
    gp.up_cov[k] = accel.terms[k].du_dy * accel.mean_cov[k] * accel.terms[k].du_dy.transpose();
  }
  gp.mw.resize(data.motions.size());
  gp.w_static.assign(n_static, 1.0);
  gp.w_motion.assign(data.motions.size(), 1.0);
  return gp;
}

// Refuses motion sets that hardly turn about some axis (see
// ReferenceFreeOptions::min_rotation_axis_ratio); `fisher` names the
// parameters.
void CheckRotationAxes(const ReferenceFreeOptions& options, const ReferenceFreeData& data,
                       const SensorParams& p, const ParamMatrix& fisher) {
  const auto eig = RotationScatter(p, data);
  const double ratio =
      std::sqrt(std::max(0.0, eig.eigenvalues()[0]) / std::max(1e-300, eig.eigenvalues()[2]));
  if (ratio >= options.min_rotation_axis_ratio) return;
  const Eigen::Vector3d axis = eig.eigenvectors().col(0);
  std::string names =
      UndeterminedParams(fisher, AllParams(),
                         options.min_rotation_axis_ratio * options.min_rotation_axis_ratio);
  if (names.empty()) names = "the scale and misalignments of that axis";
  throw Error(ErrorKind::kNumerical,
              "gyro: the training motions hardly turn about " + DirectionText(axis) +
                  " (accelerometer frame; RMS rotation " + std::to_string(ratio) +
                  " of that about the strongest axis), so " + names + " are not determined",
              "add motions between static poses that rotate about " + DirectionText(axis));
}

// Start: bias from the static means (weighted by samples), scale from the
// nominal or an isotropic scale search over the motions.
SensorParams GyroStart(const ReferenceFreeOptions& options, const GyroProblem& gp,
                       const std::optional<SensorParams>& nominal, std::string* start_text) {
  const ReferenceFreeData& data = gp.data;
  Eigen::Vector3d b0 = Eigen::Vector3d::Zero();
  double n_sum = 0;
  for (size_t k : gp.train_static) {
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
    return start;
  }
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
    for (size_t m : gp.train_motion) {
      const auto& mo = data.motions[m];
      const IntegratedRotation ir = IntegrateRotation(p, mo.intervals, false);
      cost += (ir.R.transpose() * gp.Up(mo.from) - gp.Up(mo.to)).squaredNorm();
    }
    if (cost < best) {
      best = cost;
      best_s = s;
    }
  }
  start.k = Eigen::Vector3d::Constant(best_s);
  start.b = b0;
  *start_text += "gyro: isotropic scale search, bias from the static poses";
  return start;
}

// Gauss-Newton information of the weighted training residuals at `p` and
// their cost; the motions' whitened mismatches and Jacobians in e / j (all
// motions) when given.
ParamMatrix GyroFisher(const GyroProblem& gp, const SensorParams& p, double* cost,
                       std::vector<Eigen::Vector2d>* e = nullptr,
                       std::vector<MotionJacobian>* j = nullptr,
                       std::vector<Eigen::Vector3d>* w = nullptr,
                       std::vector<Eigen::Matrix3d>* r = nullptr) {
  const size_t n_motion = gp.data.motions.size();
  std::vector<Eigen::Vector2d> e_local(n_motion);
  std::vector<MotionJacobian> j_local(n_motion);
  if (!e) e = &e_local;
  if (!j) j = &j_local;
  e->resize(n_motion);
  j->resize(n_motion);
  if (w) {
    w->resize(n_motion);
    r->resize(n_motion);
    for (size_t m = 0; m < n_motion; ++m) {
      gp.MotionResidual(p, m, &(*e)[m], &(*j)[m], &(*w)[m], &(*r)[m]);
    }
  } else {
    for (size_t m : gp.train_motion) gp.MotionResidual(p, m, &(*e)[m], &(*j)[m]);
  }
  ParamMatrix h = ParamMatrix::Zero();
  *cost = 0;
  for (size_t k : gp.train_static) {
    Eigen::Matrix<double, 3, kNumParams> jk = Eigen::Matrix<double, 3, kNumParams>::Zero();
    jk.block<3, 3>(0, kBx) = -std::sqrt(gp.w_static[k]) * gp.whiten_static[k];
    h += jk.transpose() * jk;
    *cost += gp.w_static[k] * gp.StaticResidual(p, k).squaredNorm();
  }
  for (size_t m : gp.train_motion) {
    const MotionJacobian jm = std::sqrt(gp.w_motion[m]) * (*j)[m];
    h += jm.transpose() * jm;
    *cost += gp.w_motion[m] * (*e)[m].squaredNorm();
  }
  return h;
}

// The least-squares problem of the current weights (sparsity, residuals).
LeastSquaresProblem GyroLeastSquares(const GyroProblem& gp, GyroRows* rows) {
  LeastSquaresProblem problem;
  problem.num_params = kNumParams;
  problem.num_residuals =
      static_cast<int>(3 * gp.train_static.size() + 2 * gp.train_motion.size());
  for (size_t i = 0; i < gp.train_static.size(); ++i) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        problem.jac_rows.push_back(static_cast<int>(3 * i) + r);
        problem.jac_cols.push_back(kBx + c);
      }
    }
  }
  rows->motion_row0 = static_cast<int>(3 * gp.train_static.size());
  for (size_t i = 0; i < gp.train_motion.size(); ++i) {
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < kNumParams; ++c) {
        problem.jac_rows.push_back(rows->motion_row0 + static_cast<int>(2 * i) + r);
        problem.jac_cols.push_back(c);
      }
    }
  }
  rows->static_nnz = 9 * gp.train_static.size();
  rows->rows = problem.num_residuals;
  problem.evaluate = [&gp, rows = *rows](const double* px, double* r, double* jac) {
    const SensorParams p = SensorParams::FromVector(Eigen::Map<const ParamVector>(px));
    for (size_t i = 0; i < gp.train_static.size(); ++i) {
      const size_t k = gp.train_static[i];
      const double s = std::sqrt(gp.w_static[k]);
      Eigen::Map<Eigen::Vector3d>(r + 3 * i) =
          s * gp.whiten_static[k] * (gp.data.statics[k].mean[1] - p.b);
      if (jac) {
        for (int rr = 0; rr < 3; ++rr) {
          for (int c = 0; c < 3; ++c) jac[9 * i + 3 * rr + c] = -s * gp.whiten_static[k](rr, c);
        }
      }
    }
    for (size_t i = 0; i < gp.train_motion.size(); ++i) {
      const size_t m = gp.train_motion[i];
      const double s = std::sqrt(gp.w_motion[m]);
      Eigen::Vector2d e;
      MotionJacobian j;
      gp.MotionResidual(p, m, &e, jac ? &j : nullptr);
      r[rows.motion_row0 + 2 * i] = s * e[0];
      r[rows.motion_row0 + 2 * i + 1] = s * e[1];
      if (jac) {
        for (int rr = 0; rr < 2; ++rr) {
          for (int c = 0; c < kNumParams; ++c) {
            jac[rows.static_nnz + (2 * i + rr) * kNumParams + c] = s * j(rr, c);
          }
        }
      }
    }
    return true;
  };
  return problem;
}

// The IRLS passes from `theta` (noise weights re-evaluated at every pass,
// robust weights at each estimate); returns the passes run.
int SolveGyro(const StaticFitOptions& o, const ReferenceFreeOptions& options,
              const std::optional<SensorParams>& nominal, GyroProblem* gp, ParamVector* theta,
              SolverSummary* solver) {
  GyroRows rows;
  LeastSquaresProblem problem = GyroLeastSquares(*gp, &rows);
  int passes = 0, total_iterations = 0, checked = 0;
  const int max_passes = IrlsPasses(o.robust, options.reweight_passes);
  for (int pass = 0; pass < max_passes; ++pass) {
    gp->UpdateMotionWeights(SensorParams::FromVector(*theta));
    std::vector<double> x(theta->data(), theta->data() + kNumParams);
    SetBounds(AllParams(), nominal, o, options.bias_bound_si[1], &problem, &x);
    SolverOptions so = o.solver;
    so.start_is_near_optimum = pass > 0;
    so.check_derivatives = o.solver.check_derivatives && pass == 0;
    *solver = SolveLeastSquares(so, problem, &x);
    if (pass == 0) checked = solver->derivative_check_errors;
    total_iterations += solver->iterations;
    *theta = Eigen::Map<const ParamVector>(x.data());
    ++passes;
    // Robust weights at the estimate (noise weights refresh at the next pass).
    const SensorParams est = SensorParams::FromVector(*theta);
    gp->UpdateMotionWeights(est);
    std::vector<double> rho_s, rho_m;
    for (size_t k : gp->train_static) {
      rho_s.push_back(gp->StaticResidual(est, k).norm() / std::sqrt(3.0));
    }
    for (size_t m : gp->train_motion) {
      Eigen::Vector2d e;
      gp->MotionResidual(est, m, &e, nullptr);
      rho_m.push_back(e.norm() / std::sqrt(2.0));
    }
    const double change_s = Reweight(o.robust, rho_s, 3, gp->train_static, &gp->w_static);
    const double change_m = Reweight(o.robust, rho_m, 2, gp->train_motion, &gp->w_motion);
    const double change = std::max(change_s, change_m);
    if (pass + 1 >= options.reweight_passes && change <= o.robust.weight_tolerance) break;
  }
  solver->iterations = total_iterations;
  solver->derivative_check_errors = checked;
  return passes;
}

// The motions' and statics' quantities at the estimate the covariance and
// the residuals need.
struct GyroAtEstimate {
  SensorParams est;
  ParamMatrix h = ParamMatrix::Zero();  // Gauss-Newton information
  double cost = 0;
  std::vector<Eigen::Vector2d> e_motion;
  std::vector<MotionJacobian> j_motion;
  std::vector<Eigen::Vector3d> w_motion;  // predicted end directions
  std::vector<Eigen::Matrix3d> r_motion;  // integrated rotations
};

// Delta-method covariance h_inv meat h_inv: every noise source's effect on
// J^T r (gyroscope static means, gyroscope noise over the motions, and the
// accelerometer's direction noise through both its direct effect and the
// accelerometer estimate).
ParamMatrix GyroCovariance(const GyroProblem& gp, const GyroAtEstimate& at,
                           const ParamMatrix& h_inv) {
  const ReferenceFreeData& data = gp.data;
  const AccelStage& accel = gp.accel;
  ParamMatrix meat = ParamMatrix::Zero();
  for (size_t k : gp.train_static) {
    // Unit noise of the whitened static mean: J^T A = J_k^T (identity A).
    Eigen::Matrix<double, 3, kNumParams> j = Eigen::Matrix<double, 3, kNumParams>::Zero();
    j.block<3, 3>(0, kBx) = -std::sqrt(gp.w_static[k]) * gp.whiten_static[k];
    meat += j.transpose() * j;
  }
  std::vector<Eigen::Matrix<double, kNumParams, 3>> z(data.motions.size());
  ParamMatrix y = ParamMatrix::Zero();
  for (size_t m : gp.train_motion) {
    const auto& mo = data.motions[m];
    const Eigen::Matrix<double, kNumParams, 2> jt =
        std::sqrt(gp.w_motion[m]) * at.j_motion[m].transpose();
    z[m] = jt * gp.mw[m].whiten * gp.mw[m].basis.transpose();
    // Gyro noise integrated over the motion.
    const IntegratedRotation ir = IntegrateRotation(at.est, mo.intervals, false, &gp.pooled);
    Eigen::LLT<Eigen::Matrix3d> q_llt(ir.noise_cov);
    const Eigen::Matrix3d q_half =
        q_llt.info() == Eigen::Success ? Eigen::Matrix3d(q_llt.matrixL()) : Eigen::Matrix3d::Zero();
    const Eigen::Matrix<double, kNumParams, 3> a = z[m] * Skew(at.w_motion[m]) * q_half;
    meat += a * a.transpose();
    y += z[m] * (at.r_motion[m].transpose() * accel.terms[mo.from].du_dtheta -
                 accel.terms[mo.to].du_dtheta);
  }
  for (size_t k = 0; k < data.statics.size(); ++k) {
    Eigen::LLT<Eigen::Matrix3d> llt(accel.mean_cov[k]);
    const Eigen::Matrix3d half = llt.matrixL();
    Eigen::Matrix<double, kNumParams, 3> a = y * accel.sensitivity[k] * half;
    const Eigen::Matrix3d direct = accel.terms[k].du_dy * half;
    for (size_t m : gp.train_motion) {
      const auto& mo = data.motions[m];
      if (mo.from == static_cast<int>(k)) a += z[m] * at.r_motion[m].transpose() * direct;
      if (mo.to == static_cast<int>(k)) a -= z[m] * direct;
    }
    meat += a * a.transpose();
  }
  const ParamMatrix cov = h_inv * meat * h_inv;
  return 0.5 * (cov + cov.transpose());
}

// Per-motion and per-static residuals, their RMS and outliers at the
// estimate (fit->covariance set).
void GyroResiduals(const StaticFitOptions& o, const GyroProblem& gp, const GyroAtEstimate& at,
                   const SensorParams& raw, SensorFit* fit) {
  const ReferenceFreeData& data = gp.data;
  const SensorParams& est = at.est;
  std::vector<double> rho_s, rho_m;
  for (size_t k : gp.train_static) {
    rho_s.push_back(gp.StaticResidual(est, k).norm() / std::sqrt(3.0));
  }
  for (size_t m : gp.train_motion) rho_m.push_back(at.e_motion[m].norm() / std::sqrt(2.0));
  const double scale_static = ResidualScale(o.robust, rho_s, 3);
  const double scale_motion = ResidualScale(o.robust, rho_m, 2);
  fit->residual_scale = scale_motion;
  SplitRms rms(1);
  for (size_t m = 0; m < data.motions.size(); ++m) {
    const auto& mo = data.motions[m];
    const StaticObservation& to = data.statics[static_cast<size_t>(mo.to)];
    const IntegratedRotation raw_ir = IntegrateRotation(raw, mo.intervals, false);
    PoseResidual r;
    r.pose = to.id;
    r.train = mo.train;
    r.kind = "motion";
    r.unit = "deg";
    r.residual_si = gp.Up(mo.to) - at.w_motion[m];
    r.raw_residual_si = gp.Up(mo.to) - raw_ir.R.transpose() * gp.Up(mo.from);
    r.residual = kDegPerRad * r.residual_si;
    r.raw_residual = kDegPerRad * r.raw_residual_si;
    if (mo.train) {
      r.rho = at.e_motion[m].norm() / std::sqrt(2.0);
    } else {
      // Whitened mismatch; the estimate's uncertainty adds J Cov J^T.
      const Eigen::Matrix2d c = Eigen::Matrix2d::Identity() +
                                at.j_motion[m] * fit->covariance * at.j_motion[m].transpose();
      r.rho = std::sqrt(at.e_motion[m].dot(c.ldlt().solve(at.e_motion[m])) / 2.0);
    }
    r.weight = mo.train ? gp.w_motion[m] : 0.0;
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * scale_motion;
    rms.Add(mo.train, r.residual_si.squaredNorm(), r.raw_residual_si.squaredNorm());
    fit->residuals.push_back(r);
  }
  for (size_t k = 0; k < data.statics.size(); ++k) {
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
      r.rho = gp.StaticResidual(est, k).norm() / std::sqrt(3.0);
    } else {
      const Eigen::Matrix3d w_inv = gp.whiten_static[k].inverse();
      const Eigen::Matrix3d c = w_inv * w_inv.transpose() + fit->covariance.block<3, 3>(kBx, kBx);
      r.rho = (Whitener(c) * (s.mean[1] - est.b)).norm() / std::sqrt(3.0);
    }
    r.weight = s.train ? gp.w_static[k] : 0.0;
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * scale_static;
    fit->residuals.push_back(r);
  }
  CollectOutliers(fit);
  rms.SetCalibrated(kDegPerRad, fit);
  rms.SetRaw(kDegPerRad, fit);
}

}  // namespace

SensorFit FitGyro(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                  const ReferenceFreeData& data, const AccelStage& accel,
                  const std::optional<SensorParams>& nominal, SolverSummary* solver_out,
                  std::string* start_text) {
  GyroProblem gp = MakeGyroProblem(o, options, data, accel);
  ParamVector theta = GyroStart(options, gp, nominal, start_text).ToVector();

  // Refuse motion sets that leave an axis without rotation (at the start).
  {
    const SensorParams p0 = SensorParams::FromVector(theta);
    gp.UpdateMotionWeights(p0);
    double cost0 = 0;
    CheckRotationAxes(options, data, p0, GyroFisher(gp, p0, &cost0));
  }

  SolverSummary solver;
  const int passes = SolveGyro(o, options, nominal, &gp, &theta, &solver);
  *solver_out = solver;

  // Fisher information at the estimate, observability, covariance.
  GyroAtEstimate at;
  at.est = SensorParams::FromVector(theta);
  at.h = GyroFisher(gp, at.est, &at.cost, &at.e_motion, &at.j_motion, &at.w_motion, &at.r_motion);
  const std::string undetermined = UndeterminedParams(at.h, AllParams(), o.observability_threshold);
  if (!undetermined.empty()) {
    const Eigen::Vector3d axis = RotationScatter(at.est, data).eigenvectors().col(0);
    throw Error(ErrorKind::kNumerical,
                "gyro: parameters " + undetermined +
                    " are not determined by the training motions (least rotation about " +
                    DirectionText(axis) + " in the accelerometer frame)",
                "add motions between static poses that rotate about " + DirectionText(axis));
  }

  SensorFit fit;
  SetSolverFields(solver, o.robust, passes, &fit);
  fit.cost = at.cost;
  fit.params = theta;
  fit.covariance = GyroCovariance(gp, at, SymmetricInverse(at.h));
  fit.dof = static_cast<int>(3 * gp.train_static.size() + 2 * gp.train_motion.size()) - kNumParams;
  fit.gauge = GyroGaugeText();
  fit.residual_unit = "deg";
  GyroResiduals(o, gp, at, UncalibratedModel(nominal, at.est), &fit);
  return fit;
}

}  // namespace chambercal::fit_internal
