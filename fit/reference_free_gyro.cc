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

namespace chambercal::fit_internal {
namespace {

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

}  // namespace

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

}  // namespace chambercal::fit_internal
