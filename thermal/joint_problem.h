// The least-squares problem of one sensor in the joint refinement
// (thermal/joint_fit.h): the pose observations, the column layout of the
// unknowns (span-scaled polynomial coefficients parameter by parameter, those
// of the gyroscope's g-sensitivity K_g entry by entry, then two tangent-plane
// attitude parameters per reference-free accelerometer pose), the whitened
// residuals and their sparse Jacobian.
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <vector>

#include "core/artifacts.h"
#include "core/sensor_model.h"
#include "fit/least_squares.h"

namespace chambercal::thermal_internal {

// One pose mean of one sensor.
struct Observation {
  double dt = 0;                                    // pose temperature - t_ref [degC]
  Eigen::Vector3d y = Eigen::Vector3d::Zero();      // pose mean, output units
  Eigen::Matrix3d w = Eigen::Matrix3d::Identity();  // whitener, lower triangular
  // Known input (SI, platform frame); for an attitude pose the start
  // direction u0 (unit).
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  bool attitude = false;
  Eigen::Matrix<double, 3, 2> tangent = Eigen::Matrix<double, 3, 2>::Zero();
  int attitude_col = -1;
  // Specific force (SI, platform frame) of a gyroscope pose: the input of
  // K_g when the problem refines it (SensorProblem::g_ncoef).
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
};

// Span-scaled coefficients of each K_g entry (GSensitivityNames order).
using GCoeffs = std::array<std::vector<double>, kNumGSensitivity>;

struct SensorProblem {
  std::vector<Observation> obs;
  double span = 1;  // temperature scale of the coefficients
  double gravity = 0;
  std::array<int, kNumParams> col{};              // first column of each free parameter, -1 held
  std::array<int, kNumParams> ncoef{};            // coefficients of each free parameter
  std::array<ParamPolynomial, kNumParams> fixed;  // values of the held parameters
  // K_g, the prediction's additive term K_g(dT) f: coefficients of each
  // entry (set before SetLayout; all 0: K_g not in the problem) and their
  // first columns (after the parameters', from g_first).
  std::array<int, kNumGSensitivity> g_ncoef{}, g_col{};
  int g_first = 0;
  int num_coeffs = 0, num_nuisance = 0;  // num_coeffs counts K_g's
  std::array<std::vector<int>, 3> row_params;  // free parameters in each whitened row

  int NumParams() const { return num_coeffs + num_nuisance; }

  // Column layout for `n` coefficients per parameter (0: held at `fixed`):
  // the coefficients first, parameter by parameter, then K_g's (g_ncoef),
  // then two attitude columns per attitude pose.
  void SetLayout(const std::array<int, kNumParams>& n);

  // Unknowns of the current layout from span-scaled coefficients per
  // parameter (missing powers are 0), K_g's per entry and attitudes (2 per
  // attitude pose), and back.
  std::vector<double> Pack(const std::array<std::vector<double>, kNumParams>& c,
                           const std::vector<double>& att, const GCoeffs& g = {}) const;
  void Unpack(const std::vector<double>& x, std::array<std::vector<double>, kNumParams>* c,
              std::vector<double>* att, GCoeffs* g = nullptr) const;

  // The problem for fit/least_squares.h (refers to this object).
  LeastSquaresProblem Problem() const;

  // Residuals and sparse Jacobian at x; false when a residual is not finite.
  bool Linearize(const std::vector<double>& x, Eigen::VectorXd* r,
                 Eigen::SparseMatrix<double>* jac) const;

  // The 12 parameters at temperature offset dt (held ones from `fixed`).
  ParamVector Theta(const double* x, double dt) const;

  // K_g at temperature offset dt (zero without K_g columns).
  Eigen::Matrix3d GSensitivity(const double* x, double dt) const;

  // Row and column of every Jacobian entry, in the order Evaluate writes them.
  void Pattern(std::vector<int>* rows, std::vector<int>* cols) const;

  // Residuals and (if jac) Jacobian values in the order of Pattern().
  bool Evaluate(const double* x, double* r, double* jac) const;
};

// Gauss-Newton on the attitude parameters alone (coefficients held): each
// attitude pose's 2 unknowns against its 3 residuals, 3 iterations (the
// start is the largest model's solution, a small step away).
void RefitAttitudes(const SensorProblem& prob, std::vector<double>* x);

}  // namespace chambercal::thermal_internal
