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

}  // namespace chambercal::fit_internal
