#include "fit/g_sensitivity.h"

#include <Eigen/Cholesky>
#include <Eigen/SVD>

namespace chambercal {

Eigen::Matrix<double, 3, kNumGSensitivity> GSensitivityJacobian(const Eigen::Vector3d& f) {
  Eigen::Matrix<double, 3, kNumGSensitivity> j = Eigen::Matrix<double, 3, kNumGSensitivity>::Zero();
  for (int a = 0; a < 3; ++a) j.block<1, 3>(a, 3 * a) = f.transpose();
  return j;
}

namespace fit_internal {

bool GSensitivityDetermined(const std::vector<const PoseObservation*>& train) {
  std::vector<const PoseObservation*> statics;
  for (const PoseObservation* p : train) {
    if (p->s_true_si.isZero(0.0)) statics.push_back(p);
  }
  if (statics.size() < 4) return false;
  Eigen::MatrixXd a(static_cast<Eigen::Index>(statics.size()), 4);
  for (size_t i = 0; i < statics.size(); ++i) {
    a.row(static_cast<Eigen::Index>(i)) << statics[i]->force_si.transpose(), 1.0;
  }
  const Eigen::Vector4d norm = a.colwise().norm().transpose();
  if (!(norm.minCoeff() > 0)) return false;
  const Eigen::Vector4d sv =
      Eigen::JacobiSVD<Eigen::MatrixXd>(a * norm.cwiseInverse().asDiagonal()).singularValues();
  return sv[3] >= kGSensitivityConditioning * sv[0];
}

GSensitivityUse ChooseGSensitivity(StaticFitOptions::GSensitivity mode,
                                   const std::vector<PoseObservation>& poses) {
  std::vector<const PoseObservation*> train;
  bool force = false;
  for (const PoseObservation& p : poses) {
    force |= !p.force_si.isZero(0.0);
    if (p.train) train.push_back(&p);
  }
  if (!force) return GSensitivityUse::kNone;
  if (mode == StaticFitOptions::GSensitivity::kOff) return GSensitivityUse::kOff;
  return GSensitivityDetermined(train) ? GSensitivityUse::kEstimated
                                       : GSensitivityUse::kNotDetermined;
}

Eigen::Matrix3d EstimateGSensitivity(const std::vector<const PoseObservation*>& train,
                                     const std::vector<Eigen::Matrix3d>& whiten) {
  constexpr int kN = kNumParams + kNumGSensitivity;  // [vec(M); b; K_g row-major]
  Eigen::Matrix<double, kN, kN> ata = Eigen::Matrix<double, kN, kN>::Zero();
  Eigen::Matrix<double, kN, 1> atb = Eigen::Matrix<double, kN, 1>::Zero();
  for (size_t i = 0; i < train.size(); ++i) {
    Eigen::Matrix<double, 3, kN> a = Eigen::Matrix<double, 3, kN>::Zero();
    for (int c = 0; c < 3; ++c) {
      a.block<3, 3>(0, 3 * c) = train[i]->s_true_si[c] * Eigen::Matrix3d::Identity();
    }
    a.block<3, 3>(0, 9).setIdentity();
    a.rightCols<kNumGSensitivity>() = GSensitivityJacobian(train[i]->force_si);
    const Eigen::Matrix<double, 3, kN> wa = whiten[i] * a;
    ata += wa.transpose() * wa;
    atb += wa.transpose() * (whiten[i] * train[i]->mean);
  }
  const Eigen::Matrix<double, kN, 1> x = ata.ldlt().solve(atb);
  Eigen::Matrix3d k_g;
  for (int i = 0; i < kNumGSensitivity; ++i) k_g(i / 3, i % 3) = x[kNumParams + i];
  return k_g;
}

}  // namespace fit_internal
}  // namespace chambercal
