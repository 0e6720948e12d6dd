// The reference-free joint refinement (see ReferenceFreeOptions::joint and
// JointOutcome): both sensors and the gravity directions in one
// least-squares problem, from the sequential estimate.
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "fit/fit_util.h"
#include "fit/reference_free.h"
#include "fit/reference_free_internal.h"
#include "fit/robust_loss.h"

namespace chambercal::fit_internal {
namespace {

constexpr int kNa = kNumAccelFree, kNg = kNumParams, kNt = kNa + kNg;

// Columns and residual rows of the joint problem. Columns: the 9 free
// accelerometer parameters, the 12 gyroscope parameters, then 2 tangent
// coordinates per static with a direction (DirectionCol). Rows, in blocks:
// the accelerometer rows of each static with a direction (3 for a training
// static: norm and direction; 2 for a test static: direction only), 3 per
// training static's gyroscope mean, 2 per training motion.
struct JointLayout {
  std::vector<int> att;  // direction index per static (AttitudeIndex), -1 for none
  int n_att = 0;
  std::vector<size_t> train_static, train_motion;
  std::vector<int> accel_row0, accel_rows;  // per static: first row and row count
  int gstatic_row0 = 0;                     // first gyroscope static row
  int motion_row0 = 0;                      // first motion row
  int rows = 0;
  int num_params() const { return kNt + 2 * n_att; }
  int DirectionCol(size_t k) const { return kNt + 2 * att[k]; }
};

JointLayout MakeJointLayout(const ReferenceFreeData& data) {
  const size_t n_static = data.statics.size();
  JointLayout l;
  for (size_t m = 0; m < data.motions.size(); ++m) {
    const auto& mo = data.motions[m];
    if (!mo.train) continue;
    if (mo.from == mo.to) {
      throw Error(ErrorKind::kInput,
                  "motion segment " + std::to_string(m) + " starts and ends at static interval " +
                      std::to_string(mo.from),
                  "re-run ingest");
    }
    l.train_motion.push_back(m);
  }
  l.att = AttitudeIndex(data, &l.n_att);
  for (size_t k = 0; k < n_static; ++k) {
    if (data.statics[k].train) l.train_static.push_back(k);
  }
  l.accel_row0.assign(n_static, -1);
  l.accel_rows.assign(n_static, 0);
  int row = 0;
  for (size_t k = 0; k < n_static; ++k) {
    if (l.att[k] < 0) continue;
    l.accel_row0[k] = row;
    l.accel_rows[k] = data.statics[k].train ? 3 : 2;
    row += l.accel_rows[k];
  }
  l.gstatic_row0 = row;
  row += static_cast<int>(3 * l.train_static.size());
  l.motion_row0 = row;
  row += static_cast<int>(2 * l.train_motion.size());
  l.rows = row;
  return l;
}

// Jacobian sparsity in the order JointState::Evaluate writes the values.
void SetJointSparsity(const ReferenceFreeData& data, const JointLayout& l,
                      LeastSquaresProblem* problem) {
  auto add_row = [&](int r, const std::vector<int>& cols) {
    for (int c : cols) {
      problem->jac_rows.push_back(r);
      problem->jac_cols.push_back(c);
    }
  };
  std::vector<int> accel_cols(kNa + 2);
  for (size_t k = 0; k < data.statics.size(); ++k) {
    if (l.att[k] < 0) continue;
    for (int i = 0; i < kNa; ++i) accel_cols[i] = i;
    accel_cols[kNa] = l.DirectionCol(k);
    accel_cols[kNa + 1] = l.DirectionCol(k) + 1;
    for (int r = 0; r < l.accel_rows[k]; ++r) add_row(l.accel_row0[k] + r, accel_cols);
  }
  for (size_t i = 0; i < l.train_static.size(); ++i) {
    for (int r = 0; r < 3; ++r) {
      add_row(l.gstatic_row0 + static_cast<int>(3 * i) + r, {kNa + kBx, kNa + kBy, kNa + kBz});
    }
  }
  for (size_t i = 0; i < l.train_motion.size(); ++i) {
    const auto& mo = data.motions[l.train_motion[i]];
    std::vector<int> cols;
    for (int c = 0; c < kNg; ++c) cols.push_back(kNa + c);
    for (int k : {mo.from, mo.to}) {
      cols.push_back(l.DirectionCol(static_cast<size_t>(k)));
      cols.push_back(l.DirectionCol(static_cast<size_t>(k)) + 1);
    }
    for (int r = 0; r < 2; ++r) add_row(l.motion_row0 + static_cast<int>(2 * i) + r, cols);
  }
  problem->num_params = l.num_params();
  problem->num_residuals = l.rows;
}

// The joint problem's fixed data (noise, robust weights) and the state of a
// pass (direction centres, tangent bases, whiteners).
struct JointState {
  JointState(const ReferenceFreeData& d, const AccelStage& a, const JointLayout& layout)
      : data(d), accel(a), l(layout), accel_base(a.params.ToVector()) {}
  const ReferenceFreeData& data;
  const AccelStage& accel;
  const JointLayout& l;
  ParamVector accel_base;
  // Robust weights of the sequential stages.
  std::vector<double> w_accel, w_gstatic, w_motion;
  // Gyroscope noise: pooled per-sample covariance, whitened static means.
  Eigen::Matrix3d pooled;
  std::vector<Eigen::Matrix3d> whiten_static;
  std::vector<Eigen::Vector3d> u0;  // direction centres
  std::vector<Eigen::Matrix<double, 3, 2>> basis;
  // Whiteners of the pass (fixed while solving).
  std::vector<Eigen::Matrix3d> w_acc;
  std::vector<Eigen::Matrix2d> w_mot;
  double cost_parts[2] = {0, 0};  // accelerometer rows; gyroscope and motion rows

  // The direction u(d) = (u0 + B d) / |u0 + B d| of static k and du/dd.
  Eigen::Vector3d Direction(size_t k, const double* x, Eigen::Matrix<double, 3, 2>* j) const {
    const Eigen::Vector3d v = u0[k] + basis[k] * Eigen::Vector2d(x[0], x[1]);
    const double n = v.norm();
    const Eigen::Vector3d u = v / n;
    if (j) *j = (Eigen::Matrix3d::Identity() - u * u.transpose()) * basis[k] / n;
    return u;
  }

  // Tangent bases at the centres and the whiteners of the rows at (pa, pg).
  void UpdateWeights(const SensorParams& pa, const SensorParams& pg) {
    for (size_t k = 0; k < data.statics.size(); ++k) {
      basis[k] = TangentBasis(u0[k]);
      if (l.att[k] < 0) continue;
      const NormTerm t = EvalNorm(pa, data.statics[k].mean[0]);
      Eigen::Matrix3d jy;
      jy.row(0) = t.dnorm_dy;
      jy.bottomRows<2>() = basis[k].transpose() * t.du_dy;
      const Eigen::Matrix3d cov = jy * accel.mean_cov[k] * jy.transpose();
      if (data.statics[k].train) {
        w_acc[k] = Whitener(cov);
      } else {
        w_acc[k].setZero();
        w_acc[k].topLeftCorner<2, 2>() = Whitener(Eigen::Matrix2d(cov.bottomRightCorner<2, 2>()));
      }
    }
    for (size_t m : l.train_motion) {
      const auto& mo = data.motions[m];
      const IntegratedRotation ir = IntegrateRotation(pg, mo.intervals, false, &pooled);
      const Eigen::Matrix3d sw = Skew(ir.R.transpose() * u0[static_cast<size_t>(mo.from)]);
      const auto& b = basis[static_cast<size_t>(mo.to)];
      w_mot[m] = Whitener(Eigen::Matrix2d(b.transpose() * sw * ir.noise_cov * sw.transpose() * b));
    }
  }

  void AccelRows(const SensorParams& pa, const std::vector<Eigen::Vector3d>& u,
                 const std::vector<Eigen::Matrix<double, 3, 2>>& du, double* r, double* jac,
                 size_t* nz);
  void GyroRows(const SensorParams& pg, const std::vector<Eigen::Vector3d>& u,
                const std::vector<Eigen::Matrix<double, 3, 2>>& du, double* r, double* jac,
                size_t* nz);
  // Residuals and Jacobian values (in the sparsity order of
  // SetJointSparsity); sets cost_parts.
  bool Evaluate(const double* px, double* r, double* jac) {
    const SensorParams pa = WithFree(accel_base, AccelGaugeFree(), px);
    const SensorParams pg = SensorParams::FromVector(Eigen::Map<const ParamVector>(px + kNa));
    const size_t n_static = data.statics.size();
    std::vector<Eigen::Vector3d> u(n_static);
    std::vector<Eigen::Matrix<double, 3, 2>> du(n_static);
    for (size_t k = 0; k < n_static; ++k) {
      if (l.att[k] >= 0) u[k] = Direction(k, px + l.DirectionCol(k), &du[k]);
    }
    size_t nz = 0;
    cost_parts[0] = cost_parts[1] = 0;
    AccelRows(pa, u, du, r, jac, &nz);
    GyroRows(pg, u, du, r, jac, &nz);
    return true;
  }
};

// Accelerometer mean of each static with a direction, in polar form.
void JointState::AccelRows(const SensorParams& pa, const std::vector<Eigen::Vector3d>& u,
                           const std::vector<Eigen::Matrix<double, 3, 2>>& du, double* r,
                           double* jac, size_t* nz) {
  const auto& free = AccelGaugeFree();
  const double g = data.gravity_mps2;
  for (size_t k = 0; k < data.statics.size(); ++k) {
    if (l.att[k] < 0) continue;
    const NormTerm t = EvalNorm(pa, data.statics[k].mean[0]);
    const int nr = l.accel_rows[k];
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
      r[l.accel_row0[k] + rr] = we[rr];
      cost_parts[0] += we[rr] * we[rr];
      if (jac) {
        for (int c = 0; c < kNa + 2; ++c) jac[(*nz)++] = wj(rr, c);
      }
    }
  }
}

// Gyroscope means of the training statics, then the training motions.
void JointState::GyroRows(const SensorParams& pg, const std::vector<Eigen::Vector3d>& u,
                          const std::vector<Eigen::Matrix<double, 3, 2>>& du, double* r,
                          double* jac, size_t* nz) {
  for (size_t i = 0; i < l.train_static.size(); ++i) {
    const size_t k = l.train_static[i];
    const double s = std::sqrt(w_gstatic[k]);
    const Eigen::Vector3d e = s * whiten_static[k] * (data.statics[k].mean[1] - pg.b);
    Eigen::Map<Eigen::Vector3d>(r + l.gstatic_row0 + 3 * i) = e;
    cost_parts[1] += e.squaredNorm();
    if (jac) {
      for (int rr = 0; rr < 3; ++rr) {
        for (int c = 0; c < 3; ++c) jac[(*nz)++] = -s * whiten_static[k](rr, c);
      }
    }
  }
  for (size_t i = 0; i < l.train_motion.size(); ++i) {
    const size_t m = l.train_motion[i];
    const auto& mo = data.motions[m];
    const size_t a = static_cast<size_t>(mo.from), b = static_cast<size_t>(mo.to);
    const double s = std::sqrt(w_motion[m]);
    const IntegratedRotation ir = IntegrateRotation(pg, mo.intervals, jac != nullptr);
    const Eigen::Vector3d w = ir.R.transpose() * u[a];
    const Eigen::Matrix<double, 2, 3> wb = s * w_mot[m] * basis[b].transpose();
    const Eigen::Vector2d e = wb * (w - u[b]);
    r[l.motion_row0 + 2 * i] = e[0];
    r[l.motion_row0 + 2 * i + 1] = e[1];
    cost_parts[1] += e.squaredNorm();
    if (jac) {
      Eigen::Matrix<double, 2, kNg + 4> j;
      j.leftCols<kNg>() = wb * Skew(w) * ir.J_phi_theta;
      j.block<2, 2>(0, kNg) = wb * ir.R.transpose() * du[a];
      j.block<2, 2>(0, kNg + 2) = -wb * du[b];
      for (int rr = 0; rr < 2; ++rr) {
        for (int c = 0; c < kNg + 4; ++c) jac[(*nz)++] = j(rr, c);
      }
    }
  }
}

// The state at the sequential estimate: its robust weights (accelerometer
// residuals are one per static; the gyroscope's are the motions, then the
// statics), the gyroscope noise and the accelerometer's directions.
JointState MakeJointState(const StaticFitOptions& o, const ReferenceFreeData& data,
                          const JointLayout& l, const AccelStage& accel,
                          const SensorFit& gyro_fit) {
  const size_t n_static = data.statics.size(), n_motion = data.motions.size();
  JointState js(data, accel, l);
  js.w_accel.assign(n_static, 1.0);
  js.w_gstatic.assign(n_static, 1.0);
  js.w_motion.assign(n_motion, 1.0);
  for (size_t k = 0; k < n_static && k < accel.fit.residuals.size(); ++k) {
    if (data.statics[k].train) js.w_accel[k] = accel.fit.residuals[k].weight;
  }
  for (size_t m = 0; m < n_motion && m < gyro_fit.residuals.size(); ++m) {
    if (data.motions[m].train) js.w_motion[m] = gyro_fit.residuals[m].weight;
  }
  for (size_t k = 0; k < n_static && n_motion + k < gyro_fit.residuals.size(); ++k) {
    if (data.statics[k].train) js.w_gstatic[k] = gyro_fit.residuals[n_motion + k].weight;
  }
  const StaticNoise noise = NoiseAtStatics(o, data, 1);
  js.pooled = noise.pooled;
  js.whiten_static.resize(n_static);
  for (size_t k = 0; k < n_static; ++k) js.whiten_static[k] = Whitener(noise.mean_cov[k]);
  js.u0.resize(n_static);
  for (size_t k = 0; k < n_static; ++k) js.u0[k] = accel.terms[k].u;
  js.basis.resize(n_static);
  js.w_acc.assign(n_static, Eigen::Matrix3d::Zero());
  js.w_mot.assign(n_motion, Eigen::Matrix2d::Zero());
  return js;
}

// Bounds: the sequential stages' bounds on both sensors' parameters (the
// directions are free); clamps the start parameters into them.
void SetJointBounds(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                    const std::array<std::optional<SensorParams>, 2>& nominal,
                    LeastSquaresProblem* problem, std::vector<double>* theta_a,
                    ParamVector* theta_g) {
  LeastSquaresProblem pa, pg;
  std::vector<double> xg(theta_g->data(), theta_g->data() + kNg);
  SetBounds(AccelGaugeFree(), nominal[0], o, options.bias_bound_si[0], &pa, theta_a);
  SetBounds(AllParams(), nominal[1], o, options.bias_bound_si[1], &pg, &xg);
  problem->lower = pa.lower;
  problem->upper = pa.upper;
  problem->lower.insert(problem->lower.end(), pg.lower.begin(), pg.lower.end());
  problem->upper.insert(problem->upper.end(), pg.upper.begin(), pg.upper.end());
  problem->lower.resize(static_cast<size_t>(problem->num_params), -kInfiniteBound);
  problem->upper.resize(static_cast<size_t>(problem->num_params), kInfiniteBound);
  *theta_g = Eigen::Map<const ParamVector>(xg.data());
}

// x = (theta_a, theta_g, directions at their centres).
void JointX(const std::vector<double>& theta_a, const ParamVector& theta_g,
            std::vector<double>* x) {
  std::copy(theta_a.begin(), theta_a.end(), x->begin());
  std::copy(theta_g.data(), theta_g.data() + kNg, x->begin() + kNa);
  std::fill(x->begin() + kNt, x->end(), 0.0);
}

// Gauss-Newton information at (theta_a, theta_g) with the directions
// re-centred (d = 0), directions eliminated by the Schur complement: the
// covariance of the 21 sensor parameters; sets the costs.
Eigen::MatrixXd JointCovariance(const LeastSquaresProblem& problem,
                                const std::vector<double>& theta_a, const ParamVector& theta_g,
                                JointState* js, JointOutcome* out) {
  std::vector<double> x(static_cast<size_t>(problem.num_params), 0.0);
  JointX(theta_a, theta_g, &x);
  for (size_t k = 0; k < js->data.statics.size(); ++k) js->basis[k] = TangentBasis(js->u0[k]);
  std::vector<double> res(static_cast<size_t>(problem.num_residuals));
  std::vector<double> jv(problem.jac_rows.size());
  js->Evaluate(x.data(), res.data(), jv.data());
  out->cost_accel = js->cost_parts[0];
  out->cost_gyro = js->cost_parts[1];
  Eigen::MatrixXd jd = Eigen::MatrixXd::Zero(problem.num_residuals, problem.num_params);
  for (size_t i = 0; i < jv.size(); ++i) jd(problem.jac_rows[i], problem.jac_cols[i]) += jv[i];
  const Eigen::MatrixXd h = jd.transpose() * jd;
  const int nd = problem.num_params - kNt;
  const Eigen::MatrixXd h_tt = h.topLeftCorner(kNt, kNt);
  const Eigen::MatrixXd h_td = h.topRightCorner(kNt, nd);
  const Eigen::MatrixXd h_dd = h.bottomRightCorner(nd, nd);
  const Eigen::MatrixXd schur = h_tt - h_td * SymmetricInverse(h_dd) * h_td.transpose();
  return SymmetricInverse(schur);
}

}  // namespace

std::vector<int> AttitudeIndex(const ReferenceFreeData& data, int* n_att) {
  std::vector<int> att(data.statics.size(), -1);
  *n_att = 0;
  for (size_t k = 0; k < data.statics.size(); ++k) {
    if (data.statics[k].train) att[k] = (*n_att)++;
  }
  for (const auto& m : data.motions) {
    if (!m.train) continue;
    for (int k : {m.from, m.to}) {
      if (att[static_cast<size_t>(k)] < 0) att[static_cast<size_t>(k)] = (*n_att)++;
    }
  }
  return att;
}

JointOutcome JointRefine(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                         const ReferenceFreeData& data,
                         const std::array<std::optional<SensorParams>, 2>& nominal,
                         const AccelStage& accel, const SensorFit& gyro_fit) {
  const auto& free = AccelGaugeFree();
  const size_t n_static = data.statics.size();
  const JointLayout layout = MakeJointLayout(data);
  JointState js = MakeJointState(o, data, layout, accel, gyro_fit);
  LeastSquaresProblem problem;
  SetJointSparsity(data, layout, &problem);
  problem.evaluate = [&js](const double* px, double* r, double* jac) {
    return js.Evaluate(px, r, jac);
  };

  // Start: the sequential estimate, clamped into the bounds.
  std::vector<double> theta_a(kNa);
  for (int i = 0; i < kNa; ++i) theta_a[i] = js.accel_base[free[static_cast<size_t>(i)]];
  ParamVector theta_g = gyro_fit.params;
  SetJointBounds(o, options, nominal, &problem, &theta_a, &theta_g);

  // Passes: re-centre the directions and the whitening at each estimate.
  JointOutcome out;
  std::vector<double> x(static_cast<size_t>(problem.num_params), 0.0);
  int total_iterations = 0, checked = 0;
  const int passes = std::max(1, options.reweight_passes);
  for (int pass = 0; pass < passes; ++pass) {
    JointX(theta_a, theta_g, &x);
    js.UpdateWeights(WithFree(js.accel_base, free, theta_a.data()),
                     SensorParams::FromVector(theta_g));
    SolverOptions so = o.solver;
    so.start_is_near_optimum = true;
    so.check_derivatives = o.solver.check_derivatives && pass == 0;
    out.solver = SolveLeastSquares(so, problem, &x);
    if (pass == 0) checked = out.solver.derivative_check_errors;
    total_iterations += out.solver.iterations;
    std::copy(x.begin(), x.begin() + kNa, theta_a.begin());
    theta_g = Eigen::Map<const ParamVector>(x.data() + kNa);
    for (size_t k = 0; k < n_static; ++k) {
      if (layout.att[k] >= 0) js.u0[k] = js.Direction(k, x.data() + layout.DirectionCol(k), nullptr);
    }
  }
  out.solver.iterations = total_iterations;
  out.solver.derivative_check_errors = checked;
  out.accel = WithFree(js.accel_base, free, theta_a.data());
  for (int i : kAccelGaugeFixed) out.accel.alpha[i - kAlphaXY] = 0;
  out.gyro = SensorParams::FromVector(theta_g);

  const Eigen::MatrixXd cov = JointCovariance(problem, theta_a, theta_g, &js, &out);
  out.cov_accel = Embed(cov.topLeftCorner(kNa, kNa), free);
  out.cov_gyro = cov.bottomRightCorner(kNg, kNg);
  out.up.resize(n_static);
  for (size_t k = 0; k < n_static; ++k) {
    out.up[k] =
        layout.att[k] >= 0 ? js.u0[k] : out.accel.Correct(data.statics[k].mean[0]).normalized();
  }
  return out;
}

namespace {

// The accelerometer's residuals, RMS and outliers at the joint estimate.
void AccelJointResiduals(const StaticFitOptions& o, const ReferenceFreeData& data,
                         const AccelStage& accel, const JointOutcome& j, SensorFit* fit) {
  const double g = data.gravity_mps2;
  std::vector<double> rho;
  SplitRms rms(1);
  for (size_t k = 0; k < data.statics.size() && k < fit->residuals.size(); ++k) {
    const StaticObservation& s = data.statics[k];
    const NormTerm t = EvalNorm(j.accel, s.mean[0]);
    PoseResidual& r = fit->residuals[k];
    r.residual_si = t.c - g * t.u;
    r.residual = kMilliGPerMps2 * r.residual_si;
    double var = std::pow(NormSigma(t, accel.mean_cov[k]), 2);
    if (!s.train) var += (t.dnorm_dtheta * fit->covariance * t.dnorm_dtheta.transpose())(0, 0);
    r.rho = std::abs(t.norm - g) / std::sqrt(var);
    if (s.train) rho.push_back(r.rho);
    rms.Add(s.train, (t.norm - g) * (t.norm - g));
  }
  fit->residual_scale = ResidualScale(o.robust, rho, 1);
  fit->outliers.clear();
  for (size_t k = 0; k < data.statics.size() && k < fit->residuals.size(); ++k) {
    PoseResidual& r = fit->residuals[k];
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * fit->residual_scale;
    if (r.outlier) fit->outliers.push_back(r.pose);
  }
  rms.SetCalibrated(kMilliGPerMps2, fit);
}

// The gyroscope's residuals (the motions, then the statics), RMS and
// outliers at the joint estimate.
void GyroJointResiduals(const StaticFitOptions& o, const ReferenceFreeData& data,
                        const AccelStage& accel, const JointOutcome& j, SensorFit* fit) {
  const size_t n_static = data.statics.size();
  const StaticNoise noise = NoiseAtStatics(o, data, 1);
  const Eigen::Matrix3d& pooled = noise.pooled;
  std::vector<Eigen::Matrix3d> up_cov(n_static);
  for (size_t k = 0; k < n_static; ++k) {
    const NormTerm t = EvalNorm(j.accel, data.statics[k].mean[0]);
    up_cov[k] = t.du_dy * accel.mean_cov[k] * t.du_dy.transpose();
  }
  std::vector<double> rho_s, rho_m;
  SplitRms rms(1);
  const size_t n_motion = data.motions.size();
  for (size_t m = 0; m < n_motion && m < fit->residuals.size(); ++m) {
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
    if (!mo.train) c += jt * fit->covariance * jt.transpose();
    const Eigen::Vector2d e = basis.transpose() * (w - j.up[b]);
    PoseResidual& r = fit->residuals[m];
    r.residual_si = j.up[b] - w;
    r.residual = kDegPerRad * r.residual_si;
    r.rho = std::sqrt(std::max(0.0, e.dot(c.ldlt().solve(e))) / 2.0);
    if (mo.train) rho_m.push_back(r.rho);
    rms.Add(mo.train, r.residual_si.squaredNorm());
  }
  for (size_t k = 0; k < n_static && n_motion + k < fit->residuals.size(); ++k) {
    const StaticObservation& s = data.statics[k];
    const Eigen::Matrix3d& mean_cov = noise.mean_cov[k];
    PoseResidual& r = fit->residuals[n_motion + k];
    r.residual_si = j.gyro.Correct(s.mean[1]);
    r.residual = kDegPerRad * r.residual_si;
    const Eigen::Matrix3d c =
        s.train ? mean_cov : Eigen::Matrix3d(mean_cov + fit->covariance.block<3, 3>(kBx, kBx));
    r.rho = (Whitener(c) * (s.mean[1] - j.gyro.b)).norm() / std::sqrt(3.0);
    if (s.train) rho_s.push_back(r.rho);
  }
  const double scale_m = ResidualScale(o.robust, rho_m, 2);
  const double scale_s = ResidualScale(o.robust, rho_s, 3);
  fit->residual_scale = scale_m;
  fit->outliers.clear();
  for (size_t i = 0; i < fit->residuals.size(); ++i) {
    PoseResidual& r = fit->residuals[i];
    r.outlier = r.rho > o.robust.outlier_threshold_sigma * (i < n_motion ? scale_m : scale_s);
  }
  CollectOutliers(fit);
  rms.SetCalibrated(kDegPerRad, fit);
}

}  // namespace

void UpdateJointResiduals(const StaticFitOptions& o, const ReferenceFreeData& data,
                          const AccelStage& accel, const JointOutcome& j,
                          std::array<SensorFit, 2>* fits) {
  AccelJointResiduals(o, data, accel, j, &(*fits)[0]);
  GyroJointResiduals(o, data, accel, j, &(*fits)[1]);
}

}  // namespace chambercal::fit_internal
