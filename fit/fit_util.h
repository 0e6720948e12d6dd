// Helpers shared by the fit/ estimators (not part of the stage API).
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/sensor_model.h"
#include "fit/least_squares.h"
#include "fit/robust_loss.h"
#include "fit/static_fit.h"

namespace chambercal::fit_internal {

// Standard gravity: the "g" of mg [m/s^2].
inline constexpr double kMilliGPerMps2 = 1000.0 / 9.80665;
inline constexpr double kDegPerRad = 57.295779513082320876798;

// Per-sample covariance pooled over observations: sum_i (n_i - 1) C_i /
// sum_i (n_i - 1) over the observations with n_i >= 2 (C_i the unbiased
// sample covariance of observation i, n_i its sample count); the identity
// when no observation has two samples. covs and n_samples are parallel.
Eigen::Matrix3d PooledCovariance(const std::vector<Eigen::Matrix3d>& covs,
                                 const std::vector<long long>& n_samples);

// Raises each diagonal entry to at least `floor`.
Eigen::Matrix3d Floored(Eigen::Matrix3d c, double floor);

// Covariance of one pose's (or static's) mean: by o.weighting the pooled
// per-sample covariance `pooled` or the pose's own sample covariance floored
// at o.variance_floor, over its sample count (at least 1).
Eigen::Matrix3d MeanCovariance(const StaticFitOptions& o, const Eigen::Matrix3d& pooled,
                               const Eigen::Matrix3d& sample_cov, long long n_samples);

// Whitener of an N x N covariance (N = 2 or 3): W = inv(L) with cov = L L^T
// the Cholesky factorisation, so W is LOWER triangular and W^T W = inv(cov);
// W e then has unit covariance, and row i of W e depends on e_0..e_i only.
// When cov is not positive definite (LLT fails), the diagonal
// diag(1 / sqrt(max(cov_ii, 1e-300))) instead.
template <typename Derived>
Eigen::Matrix<double, Derived::RowsAtCompileTime, Derived::RowsAtCompileTime> Whitener(
    const Eigen::MatrixBase<Derived>& cov_in) {
  using Matrix = Eigen::Matrix<double, Derived::RowsAtCompileTime, Derived::RowsAtCompileTime>;
  const Matrix cov = cov_in;
  Eigen::LLT<Matrix> llt(cov);
  if (llt.info() != Eigen::Success) {
    return cov.diagonal().cwiseMax(1e-300).cwiseInverse().cwiseSqrt().asDiagonal();
  }
  return llt.matrixL().solve(Matrix::Identity());
}

// Orthonormal basis [b1 b2] (3x2) of the plane orthogonal to the unit vector
// u, with (b1, b2, u) right-handed: b1 = u x e_a / |u x e_a| for the axis e_a
// of u's smallest absolute component (the first such axis on ties), b2 =
// u x b1. The basis depends on u only (no state), so a direction's tangent
// coordinates are reproducible; it jumps where the smallest component
// changes, so parametrise about a fixed centre, not across such a change.
Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& u);

// The bounds of a problem over the parameters `free` (indices into
// ParamNames()), one set for every estimator: each alpha within
// +-o.max_alpha_rad; with a nominal, each k_i within
// +-o.sensitivity_bound_fraction |nominal k_i| of it and, when bias_bound >
// 0, each b_i within +-bias_bound |nominal k_i| of nominal b_i [bias_bound
// in SI units]; the rest unbounded. Clamps x (values of `free`) into them.
void SetBounds(const std::vector<int>& free, const std::optional<SensorParams>& nominal,
               const StaticFitOptions& o, double bias_bound, LeastSquaresProblem* problem,
               std::vector<double>* x);

// The "before calibration" model: the nominal one (sensor profile) when
// given, else the isotropic scale of `estimate` (mean of its k) with zero
// bias and misalignments.
SensorParams UncalibratedModel(const std::optional<SensorParams>& nominal,
                               const SensorParams& estimate);

// IRLS step: the weights (*weight)[index[i]] = RobustWeight(rho_i / s) with
// s = ResidualScale(o, rho, components); returns the largest change of a
// weight.
double Reweight(const RobustLossOptions& o, const std::vector<double>& rho, int components,
                const std::vector<size_t>& index, std::vector<double>* weight);

// Sums of squared residuals over the training and the test residuals, after
// and before calibration, and the RMS of each.
class SplitRms {
 public:
  // `components` per residual: the RMS is per component (3 for a per-axis
  // RMS of pose vectors; 1 when the squares are already per residual).
  explicit SplitRms(int components) : components_(components) {}
  void Add(bool train, double squared, double raw_squared = 0) {
    const int split = train ? 0 : 1;
    sum_[split] += squared;
    raw_sum_[split] += raw_squared;
    ++count_[split];
  }
  // fit->rms_train_si / rms_test_si and, times to_unit, rms_train / rms_test.
  void SetCalibrated(double to_unit, SensorFit* fit) const;
  // The same for the rms_raw_* fields.
  void SetRaw(double to_unit, SensorFit* fit) const;

 private:
  double Rms(const double* sum, int split) const;
  int components_;
  double sum_[2] = {0, 0}, raw_sum_[2] = {0, 0};
  int count_[2] = {0, 0};
};

// The solver's outcome and the robust loss in `fit`: status, converged,
// iterations, robust_loss, robust_scale_sigma (0 without a loss) and
// robust_iterations = passes.
void SetSolverFields(const SolverSummary& solver, const RobustLossOptions& robust, int passes,
                     SensorFit* fit);

// Adds the poses of the residuals flagged as outliers to fit->outliers, each
// once, sorted.
void CollectOutliers(SensorFit* fit);

// An axis or plane normal as text: "+x", "+y", "+z" when within 1.8 deg of
// an axis, otherwise "(x, y, z)" with two decimals; sign chosen so that the
// largest component is positive.
std::string DirectionText(const Eigen::Vector3d& v);

// Names of the parameters carrying the (near) null space of a Fisher
// information over the parameters `index` (indices into ParamNames()),
// after scaling to unit diagonal: eigenvalues below threshold * largest.
// Empty when all are determined.
std::string UndeterminedParams(const Eigen::MatrixXd& fisher, const std::vector<int>& index,
                               double threshold);

// Inverse of a symmetric positive semi-definite matrix via its eigen
// decomposition (directions with eigenvalue <= 0 get zero).
Eigen::MatrixXd SymmetricInverse(const Eigen::MatrixXd& m);

// 0, 1, ..., kNumParams - 1: the index list of all 12 parameters.
const std::vector<int>& AllParams();

// Embeds an n x n matrix over the parameters `index` into a 12 x 12 one
// (zero elsewhere).
ParamMatrix Embed(const Eigen::MatrixXd& m, const std::vector<int>& index);

// SensorFit::crb_noise of a bound from the profile's noise or the pooled one.
inline const char* CrbNoiseSource(bool from_profile) {
  return from_profile ? "profile" : "pooled";
}

// Fills SensorFit::correlation and std_over_crb from covariance and crb.
void FinishUncertainty(SensorFit* fit);

// Comma-separated list of ids.
std::string IdList(const std::vector<int>& ids);

}  // namespace chambercal::fit_internal
