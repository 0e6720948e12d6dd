#include "thermal/cholmod_solve.h"

#include <Eigen/CholmodSupport>

namespace chambercal {

CholmodStatus CholmodSolveSpd(const Eigen::SparseMatrix<double>& a, const Eigen::MatrixXd& b,
                              Eigen::MatrixXd* x) {
  Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>, Eigen::Lower> chol(a);
  if (chol.info() != Eigen::Success) return CholmodStatus::kNotPositiveDefinite;
  *x = chol.solve(b);
  return chol.info() == Eigen::Success ? CholmodStatus::kOk : CholmodStatus::kSolveFailed;
}

}  // namespace chambercal
