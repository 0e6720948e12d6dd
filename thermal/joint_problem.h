// The least-squares problem of one sensor in the joint refinement
// (thermal/joint_fit.h): the pose observations, the column layout of the
// unknowns (span-scaled polynomial coefficients parameter by parameter, then
// two tangent-plane attitude parameters per reference-free accelerometer
// pose), the whitened residuals and their sparse Jacobian.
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
};

struct SensorProblem {
  std::vector<Observation> obs;
  double span = 1;  // temperature scale of the coefficients
  double gravity = 0;
  std::array<int, kNumParams> col{};              // first column of each free parameter, -1 held
  std::array<int, kNumParams> ncoef{};            // coefficients of each free parameter
  std::array<ParamPolynomial, kNumParams> fixed;  // values of the held parameters
  int num_coeffs = 0, num_nuisance = 0;
  std::array<std::vector<int>, 3> row_params;  // free parameters in each whitened row

  int NumParams() const { return num_coeffs + num_nuisance; }

  // Column layout for `n` coefficients per parameter (0: held at `fixed`):
  // the coefficients first, parameter by parameter, then two attitude
  // columns per attitude pose.
  void SetLayout(const std::array<int, kNumParams>& n);

  // Unknowns of the current layout from span-scaled coefficients per
  // parameter (missing powers are 0) and attitudes (2 per attitude pose),
  // and back.
  std::vector<double> Pack(const std::array<std::vector<double>, kNumParams>& c,
                           const std::vector<double>& att) const;
  void Unpack(const std::vector<double>& x, std::array<std::vector<double>, kNumParams>* c,
              std::vector<double>* att) const;

  // The problem for fit/least_squares.h (refers to this object).
  LeastSquaresProblem Problem() const;

  // Residuals and sparse Jacobian at x; false when a residual is not finite.
  bool Linearize(const std::vector<double>& x, Eigen::VectorXd* r,
                 Eigen::SparseMatrix<double>* jac) const;

  // The 12 parameters at temperature offset dt (held ones from `fixed`).
  ParamVector Theta(const double* x, double dt) const;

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
