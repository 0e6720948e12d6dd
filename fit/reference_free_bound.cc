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

namespace chambercal {

using namespace fit_internal;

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

}  // namespace chambercal
