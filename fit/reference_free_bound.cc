// Cramer-Rao bounds of the reference-free problem (ReferenceFreeCramerRao):
// the whitened Jacobian of the linearised measurement model, then Schur
// complements over the nuisance directions.
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "fit/fit_util.h"
#include "fit/reference_free.h"
#include "fit/reference_free_internal.h"

namespace chambercal {

using namespace fit_internal;

namespace {

constexpr int kNTheta = kNumAccelFree + kNumParams;  // columns of both sensors

// Whitened Jacobian of the measurements over (9 free accelerometer
// parameters, 12 gyroscope parameters, 2 tangent angles per direction).
// Rows: 3 per static with a direction (its accelerometer mean), 3 per
// training static (its gyroscope mean), 2 per training motion.
struct BoundJacobian {
  Eigen::MatrixXd j;
  std::vector<int> att;               // AttitudeIndex
  std::vector<int> accel_train_rows;  // first row of each training static's accelerometer mean
  int DirectionCol(size_t k) const { return kNTheta + 2 * att[k]; }
};

BoundJacobian MakeBoundJacobian(const SensorParams& accel, const SensorParams& gyro,
                                const ReferenceFreeData& data,
                                const std::vector<Eigen::Vector3d>& up,
                                const std::array<Eigen::Matrix3d, 2>& sample_cov) {
  const auto& free = AccelGaugeFree();
  const double g = data.gravity_mps2;
  const size_t n_static = data.statics.size();
  BoundJacobian b;
  int n_att = 0;
  b.att = AttitudeIndex(data, &n_att);
  int n_train_static = 0, n_train_motion = 0;
  for (const auto& s : data.statics) n_train_static += s.train ? 1 : 0;
  for (const auto& m : data.motions) n_train_motion += m.train ? 1 : 0;
  const int n_rows = 3 * n_att + 3 * n_train_static + 2 * n_train_motion;
  Eigen::MatrixXd& j = b.j;
  j = Eigen::MatrixXd::Zero(n_rows, kNTheta + 2 * n_att);
  std::vector<Eigen::Matrix<double, 3, 2>> basis(n_static);
  for (size_t k = 0; k < n_static; ++k) basis[k] = TangentBasis(up[k]);
  int row = 0;
  // Accelerometer means: y = Predict(g u_k).
  for (size_t k = 0; k < n_static; ++k) {
    if (b.att[k] < 0) continue;
    const double n = static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
    const Eigen::Matrix3d w = Whitener(sample_cov[0] / n);
    ParamJacobian j_theta;
    Eigen::Matrix3d j_true;
    accel.Predict(g * up[k], &j_theta, &j_true);
    for (int i = 0; i < kNumAccelFree; ++i) {
      j.block<3, 1>(row, i) = w * j_theta.col(free[static_cast<size_t>(i)]);
    }
    j.block<3, 2>(row, b.DirectionCol(k)) = w * j_true * (g * basis[k]);
    if (data.statics[k].train) b.accel_train_rows.push_back(row);
    row += 3;
  }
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
    const size_t a = static_cast<size_t>(m.from), e = static_cast<size_t>(m.to);
    const Eigen::Vector3d w = ir.R.transpose() * up[a];
    const Eigen::Matrix3d sw = Skew(w);
    const Eigen::Matrix2d wh =
        Whitener(Eigen::Matrix2d(basis[e].transpose() * sw * ir.noise_cov * sw.transpose() *
                                 basis[e]));
    j.block<2, kNumParams>(row, kNumAccelFree) = wh * basis[e].transpose() * sw * ir.J_phi_theta;
    j.block<2, 2>(row, b.DirectionCol(a)) += wh * basis[e].transpose() * ir.R.transpose() * basis[a];
    j.block<2, 2>(row, b.DirectionCol(e)) -= wh;
    row += 2;
  }
  return b;
}

// The same rows with the test statics' accelerometer means reduced to
// their direction: in whitened output space the direction of c = T inv(K)
// (y - b) does not see a change of y - b along itself, so that component
// (v = W (y - b)) is removed from the rows.
Eigen::MatrixXd SplitRows(const BoundJacobian& b, const SensorParams& accel,
                          const ReferenceFreeData& data, const std::vector<Eigen::Vector3d>& up,
                          const Eigen::Matrix3d& accel_sample_cov) {
  const double g = data.gravity_mps2;
  Eigen::MatrixXd j_split = b.j;
  int r0 = 0;
  for (size_t k = 0; k < data.statics.size(); ++k) {
    if (b.att[k] < 0) continue;
    if (!data.statics[k].train) {
      const double n = static_cast<double>(std::max<long long>(1, data.statics[k].n_samples));
      const Eigen::Vector3d v =
          Whitener(accel_sample_cov / n) * (accel.Predict(g * up[k]) - accel.b);
      const Eigen::Matrix<double, 3, 2> q = TangentBasis(v.normalized());
      const Eigen::MatrixXd rows = b.j.middleRows(r0, 3);
      j_split.middleRows(r0, 3).setZero();
      j_split.middleRows(r0, 2) = q.transpose() * rows;
    }
    r0 += 3;
  }
  return j_split;
}

// Information of the first n_keep columns of jj with the others eliminated.
Eigen::MatrixXd Schur(const Eigen::MatrixXd& jj, int n_keep) {
  const Eigen::MatrixXd f = jj.transpose() * jj;
  const Eigen::MatrixXd f_tt = f.topLeftCorner(n_keep, n_keep);
  const Eigen::MatrixXd f_tp = f.topRightCorner(n_keep, f.cols() - n_keep);
  const Eigen::MatrixXd f_pp = f.bottomRightCorner(f.cols() - n_keep, f.cols() - n_keep);
  return Eigen::MatrixXd(f_tt - f_tp * f_pp.ldlt().solve(f_tp.transpose()));
}

// Accelerometer only: its training rows, the accelerometer and direction
// columns of the training statics.
ParamMatrix AccelOnlyBound(const BoundJacobian& b, const ReferenceFreeData& data) {
  std::vector<int> cols;
  for (int i = 0; i < kNumAccelFree; ++i) cols.push_back(i);
  for (size_t k = 0; k < data.statics.size(); ++k) {
    if (data.statics[k].train) {
      cols.push_back(b.DirectionCol(k));
      cols.push_back(b.DirectionCol(k) + 1);
    }
  }
  Eigen::MatrixXd ja(3 * b.accel_train_rows.size(), cols.size());
  for (size_t r = 0; r < b.accel_train_rows.size(); ++r) {
    for (size_t c = 0; c < cols.size(); ++c) {
      ja.block<3, 1>(3 * static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)) =
          b.j.block<3, 1>(b.accel_train_rows[r], cols[c]);
    }
  }
  return Embed(SymmetricInverse(Schur(ja, kNumAccelFree)), AccelGaugeFree());
}

}  // namespace

ReferenceFreeBound ReferenceFreeCramerRao(const SensorParams& accel, const SensorParams& gyro,
                                          const ReferenceFreeData& data,
                                          const std::vector<Eigen::Vector3d>& up,
                                          const std::array<Eigen::Matrix3d, 2>& sample_cov) {
  const auto& free = AccelGaugeFree();
  const BoundJacobian b = MakeBoundJacobian(accel, gyro, data, up, sample_cov);
  ReferenceFreeBound bound;
  bound.accel = AccelOnlyBound(b, data);
  const Eigen::MatrixXd joint = SymmetricInverse(Schur(b.j, kNTheta));
  bound.accel_joint = Embed(joint.topLeftCorner(kNumAccelFree, kNumAccelFree), free);
  bound.gyro = joint.bottomRightCorner(kNumParams, kNumParams);
  const Eigen::MatrixXd split =
      SymmetricInverse(Schur(SplitRows(b, accel, data, up, sample_cov[0]), kNTheta));
  bound.accel_joint_split = Embed(split.topLeftCorner(kNumAccelFree, kNumAccelFree), free);
  bound.gyro_joint_split = split.bottomRightCorner(kNumParams, kNumParams);
  return bound;
}

}  // namespace chambercal
