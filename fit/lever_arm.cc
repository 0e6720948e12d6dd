#include "fit/lever_arm.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>

#include "core/error.h"

namespace chambercal {

Eigen::Matrix3d LeverArmJacobian(const Eigen::Vector3d& w) {
  return w * w.transpose() - w.squaredNorm() * Eigen::Matrix3d::Identity();
}

Eigen::Matrix<double, 3, Eigen::Dynamic> PoseJacobian(const SensorParams& params,
                                                      const PoseObservation& o, bool with_lever_arm,
                                                      bool with_g_sensitivity) {
  ParamJacobian j;
  params.Predict(o.s_true_si, &j);
  Eigen::Matrix<double, 3, Eigen::Dynamic> out(
      3, FittedParamCount(with_lever_arm, with_g_sensitivity));
  out.leftCols<kNumParams>() = j;
  if (with_lever_arm) out.middleCols<3>(kNumParams) = params.M() * o.lever;
  if (with_g_sensitivity) out.rightCols<kNumGSensitivity>() = GSensitivityJacobian(o.force_si);
  return out;
}

int FittedParamCount(bool with_lever_arm, bool with_g_sensitivity) {
  return kNumParams + (with_lever_arm ? 3 : 0) + (with_g_sensitivity ? kNumGSensitivity : 0);
}

namespace fit_internal {

bool LeverArmDetermined(const std::vector<const PoseObservation*>& train) {
  Eigen::Matrix3d info = Eigen::Matrix3d::Zero();
  for (const PoseObservation* p : train) info += p->lever.transpose() * p->lever;
  const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(info).eigenvalues();
  return ev[2] > 0 && ev[0] >= kLeverArmConditioning * ev[2];
}

LeverArmUse ChooseLeverArm(StaticFitOptions::LeverArm mode,
                           const std::vector<PoseObservation>& poses) {
  std::vector<const PoseObservation*> train;
  bool spinning = false;
  for (const PoseObservation& p : poses) {
    spinning |= p.Spinning();
    if (p.train) train.push_back(&p);
  }
  if (!spinning) return LeverArmUse::kNone;
  switch (mode) {
    case StaticFitOptions::LeverArm::kIgnore:
      return LeverArmUse::kIgnored;
    case StaticFitOptions::LeverArm::kExclude:
      return LeverArmUse::kExcluded;
    case StaticFitOptions::LeverArm::kAuto:
      return LeverArmDetermined(train) ? LeverArmUse::kEstimated : LeverArmUse::kExcluded;
    case StaticFitOptions::LeverArm::kEstimate:
      if (LeverArmDetermined(train)) return LeverArmUse::kEstimated;
      throw Error(ErrorKind::kNumerical,
                  "accelerometer: the training rate-table spins do not turn about two "
                  "non-parallel axes, so the lever arm is not determined",
                  "add spins about another axis to the plan, or pass --lever-arm exclude");
  }
  return LeverArmUse::kNone;
}

Eigen::Vector3d EstimateLeverArm(const std::vector<const PoseObservation*>& train,
                                 const std::vector<Eigen::Matrix3d>& whiten,
                                 const Eigen::Matrix3d& m0, const Eigen::Vector3d& b0) {
  using Mat15 = Eigen::Matrix<double, 15, 15>;
  using Vec15 = Eigen::Matrix<double, 15, 1>;
  Eigen::Matrix3d m = m0;
  Eigen::Vector3d b = b0, r = Eigen::Vector3d::Zero();
  // The model is bilinear in (M, r) with a small product term: Gauss-Newton
  // converges in a few steps; 50 bounds a pathological case.
  for (int iter = 0; iter < 50; ++iter) {
    Mat15 jtj = Mat15::Zero();
    Vec15 jtr = Vec15::Zero();
    for (size_t i = 0; i < train.size(); ++i) {
      const PoseObservation& p = *train[i];
      const Eigen::Vector3d s = p.s_true_si + p.lever * r;
      Eigen::Matrix<double, 3, 15> a;
      for (int c = 0; c < 3; ++c) a.block<3, 3>(0, 3 * c) = s[c] * Eigen::Matrix3d::Identity();
      a.block<3, 3>(0, 9).setIdentity();
      a.block<3, 3>(0, 12) = m * p.lever;
      const Eigen::Matrix<double, 3, 15> wa = whiten[i] * a;
      jtj += wa.transpose() * wa;
      jtr += wa.transpose() * (whiten[i] * (p.mean - m * s - b));
    }
    const Vec15 step = jtj.ldlt().solve(jtr);
    for (int c = 0; c < 3; ++c) m.col(c) += step.segment<3>(3 * c);
    b += step.segment<3>(9);
    r += step.segment<3>(12);
    if (step.segment<3>(12).norm() <= 1e-12 * std::max(1.0, r.norm())) break;
  }
  return r;
}

}  // namespace fit_internal
}  // namespace chambercal
