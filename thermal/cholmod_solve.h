// The joint fit's sparse Cholesky solves, with CHOLMOD (SuiteSparse). Only
// cholmod_solve.cc includes CHOLMOD headers; callers pass Eigen matrices.
#pragma once

#include <Eigen/Dense>
#include <Eigen/SparseCore>

namespace chambercal {

enum class CholmodStatus { kOk, kNotPositiveDefinite, kSolveFailed };

// x = inv(a) b for a symmetric positive definite `a` of which the lower
// triangle is read: CHOLMOD's supernodal Cholesky factorisation.
CholmodStatus CholmodSolveSpd(const Eigen::SparseMatrix<double>& a, const Eigen::MatrixXd& b,
                              Eigen::MatrixXd* x);

}  // namespace chambercal
