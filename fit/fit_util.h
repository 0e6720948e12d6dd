// Helpers shared by the fit/ estimators (not part of the stage API).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/sensor_model.h"

namespace chambercal::fit_internal {

// Standard gravity: the "g" of mg [m/s^2].
inline constexpr double kMilliGPerMps2 = 1000.0 / 9.80665;
inline constexpr double kDegPerRad = 57.295779513082320876798;

// Sample covariance pooled over observations (weights n - 1); identity when
// no observation has two samples.
Eigen::Matrix3d PooledCovariance(const std::vector<Eigen::Matrix3d>& covs,
                                 const std::vector<long long>& n_samples);

// Raises each diagonal entry to at least `floor`.
Eigen::Matrix3d Floored(Eigen::Matrix3d c, double floor);

// W with W^T W = inv(cov) (inverse Cholesky factor); a diagonal fallback when
// cov is not positive definite.
Eigen::Matrix3d Whitener(const Eigen::Matrix3d& cov);

// Unit vectors b1, b2 spanning the plane orthogonal to unit u (3x2).
Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& u);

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

// Embeds an n x n matrix over the parameters `index` into a 12 x 12 one
// (zero elsewhere).
ParamMatrix Embed(const Eigen::MatrixXd& m, const std::vector<int>& index);

// Fills SensorFit::correlation and std_over_crb from covariance and crb.
void FinishUncertainty(SensorFit* fit);

// Comma-separated list of ids.
std::string IdList(const std::vector<int>& ids);

}  // namespace chambercal::fit_internal
