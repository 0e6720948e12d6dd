// The table between the joint fit (joint_fit.cc) and the CHOLMOD module
// (cholmod_module.cc, built as libchambercal_cholmod.so and loaded on first
// use, see core/module_loader.h). Only this module includes CHOLMOD headers
// or links SuiteSparse.
#pragma once

#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <cstdint>

namespace chambercal {

enum class CholmodStatus { kOk, kNotPositiveDefinite, kSolveFailed };

struct CholmodModule {
  // kCholmodModuleSignature of the module's build (see IpoptModule).
  uint64_t signature;
  // x = inv(a) b for a symmetric positive definite `a` of which the lower
  // triangle is read: CHOLMOD's supernodal Cholesky factorisation.
  CholmodStatus (*solve_spd)(const Eigen::SparseMatrix<double>& a, const Eigen::MatrixXd& b,
                             Eigen::MatrixXd* x);
};

inline constexpr uint64_t kCholmodModuleSignature =
    (uint64_t{1} << 48) | (uint64_t{sizeof(Eigen::SparseMatrix<double>)} << 32) |
    (uint64_t{sizeof(Eigen::MatrixXd)} << 16);
inline constexpr char kCholmodModuleFile[] = "libchambercal_cholmod.so";
inline constexpr char kCholmodModuleEntry[] = "chambercal_cholmod_module_v1";

// The module's solve_spd, loading the module on first use (Error(kIo) when it
// cannot be loaded).
CholmodStatus CholmodSolveSpd(const Eigen::SparseMatrix<double>& a, const Eigen::MatrixXd& b,
                              Eigen::MatrixXd* x);

}  // namespace chambercal
