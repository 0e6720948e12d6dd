// The CHOLMOD module (libchambercal_cholmod.so): the joint fit's sparse
// Cholesky solves, loaded on first use (thermal/cholmod_module.h,
// core/module_loader.h). It uses nothing of chambercal but Eigen's types.
#include <Eigen/CholmodSupport>

#include "thermal/cholmod_module.h"

namespace chambercal {
namespace {

CholmodStatus SolveSpd(const Eigen::SparseMatrix<double>& a, const Eigen::MatrixXd& b,
                       Eigen::MatrixXd* x) {
  Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>, Eigen::Lower> chol(a);
  if (chol.info() != Eigen::Success) return CholmodStatus::kNotPositiveDefinite;
  *x = chol.solve(b);
  return chol.info() == Eigen::Success ? CholmodStatus::kOk : CholmodStatus::kSolveFailed;
}

}  // namespace
}  // namespace chambercal

extern "C" __attribute__((visibility("default"))) const void* chambercal_cholmod_module_v1() {
  static const chambercal::CholmodModule kModule{chambercal::kCholmodModuleSignature,
                                                 &chambercal::SolveSpd};
  return &kModule;
}
