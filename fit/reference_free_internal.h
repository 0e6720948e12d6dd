// Pieces of the reference-free fit (fit/reference_free.h) shared by its
// files: the accelerometer stage (reference_free_accel.cc), the gyroscope
// stage (reference_free_gyro.cc), the joint refinement
// (reference_free_joint.cc) and the Cramer-Rao bound
// (reference_free_bound.cc). Not part of the stage API.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/sensor_model.h"
#include "fit/least_squares.h"
#include "fit/reference_free.h"
#include "fit/robust_loss.h"
#include "fit/static_fit.h"

namespace chambercal::fit_internal {

// Free accelerometer parameters in the gauge (AccelGaugeFree).
inline constexpr int kNumAccelFree = 9;

// The sensor `base` with the parameters `free` set to x.
SensorParams WithFree(const ParamVector& base, const std::vector<int>& free, const double* x);

// |c|, u = c / |c| and their derivatives for c = T inv(K) (y - b).
struct NormTerm {
  Eigen::Vector3d c, u;
  double norm = 0;
  Eigen::Matrix<double, 1, kNumParams> dnorm_dtheta;
  Eigen::RowVector3d dnorm_dy;
  Eigen::Matrix3d du_dy;
  ParamJacobian du_dtheta;
  Eigen::Matrix3d c_y;  // dc/dy
};

NormTerm EvalNorm(const SensorParams& p, const Eigen::Vector3d& y);

// Standard deviation of |c| for Cov(y) = mean_cov.
double NormSigma(const NormTerm& t, const Eigen::Matrix3d& mean_cov);

// One sensor's noise at the statics (0 accelerometer, 1 gyroscope): the
// per-sample covariance pooled over them (floored), and each static mean's
// covariance, the pooled or the static's own floored sample covariance (by
// o.weighting) over its sample count.
struct StaticNoise {
  Eigen::Matrix3d pooled;
  std::vector<Eigen::Matrix3d> mean_cov;
};
StaticNoise NoiseAtStatics(const StaticFitOptions& o, const ReferenceFreeData& data, int sensor);

// IRLS passes of a sequential stage: at least reweight_passes (noise weights
// depend on the parameters), with a robust loss up to its max_iterations.
inline int IrlsPasses(const RobustLossOptions& robust, int reweight_passes) {
  const bool is_robust = robust.type != RobustLossOptions::Type::kNone;
  return std::max(1, is_robust ? std::max(robust.max_iterations, reweight_passes)
                               : reweight_passes);
}

// Index of the gravity direction of every static that has one in the
// joint problem and the bound: the training statics first (in order), then
// the other end points of training motions (in motion order); -1 for the
// others. *n_att: how many.
std::vector<int> AttitudeIndex(const ReferenceFreeData& data, int* n_att);

// ------------------------------------------------------------ accelerometer
struct AccelStage {
  SensorParams params;
  SensorFit fit;
  SolverSummary solver;
  std::vector<NormTerm> terms;            // per static, at the estimate
  std::vector<Eigen::Matrix3d> mean_cov;  // Cov(y_k) used for the weights
  // d(theta)/d(y_k) of the estimate (12 x 3 per static; zero for test statics).
  std::vector<Eigen::Matrix<double, kNumParams, 3>> sensitivity;
  std::string start;  // how the start point was found
};

// The accelerometer from the gravity norms of the static means.
AccelStage FitAccel(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                    const ReferenceFreeData& data, const std::optional<SensorParams>& nominal,
                    const std::optional<Eigen::Matrix3d>& crb_sample_cov);

// The gyroscope against the accelerometer's gravity directions; appends how
// it started to *start_text.
SensorFit FitGyro(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                  const ReferenceFreeData& data, const AccelStage& accel,
                  const std::optional<SensorParams>& nominal, SolverSummary* solver_out,
                  std::string* start_text);

// ------------------------------------------------------------ joint refinement
// One-stage refinement of both sensors from the sequential estimate (see
// ReferenceFreeOptions::joint). Unknowns: the 9 free accelerometer
// parameters, the 12 gyroscope parameters and the gravity direction u_k of
// every static that carries one (training statics and the end points of
// training motions), u_k = (u0_k + B_k d_k) / |u0_k + B_k d_k| with B_k the
// tangent basis at the pass's centre u0_k. Residuals, all whitened by their
// covariance at the start of the pass:
//   accelerometer mean of static k, c_k = T inv(K) (y_k - b) in polar form,
//     (|c_k| - g, B_k^T (c_k / |c_k| - u_k)); the norm row only for training
//     statics (a test static enters through its direction alone, so its norm
//     stays held out);
//   gyroscope mean of a training static, y_k - b;
//   training motion from a to b: B_b^T (R^T u_a - u_b), gyroscope noise only
//     (the directions' noise is in the accelerometer rows).
// The robust weights of the sequential stages are kept.
struct JointOutcome {
  SensorParams accel, gyro;
  ParamMatrix cov_accel = ParamMatrix::Zero(), cov_gyro = ParamMatrix::Zero();
  std::vector<Eigen::Vector3d> up;  // per static
  SolverSummary solver;
  double cost_accel = 0, cost_gyro = 0;
};
JointOutcome JointRefine(const StaticFitOptions& o, const ReferenceFreeOptions& options,
                         const ReferenceFreeData& data,
                         const std::array<std::optional<SensorParams>, 2>& nominal,
                         const AccelStage& accel, const SensorFit& gyro_fit);

// Rewrites the per-pose residuals, RMS and outlier flags of both sensors'
// fits for the joint estimate (the raw residuals and weights are kept).
void UpdateJointResiduals(const StaticFitOptions& o, const ReferenceFreeData& data,
                          const AccelStage& accel, const JointOutcome& j,
                          std::array<SensorFit, 2>* fits);

}  // namespace chambercal::fit_internal
