// CholmodSolveSpd: the CHOLMOD module's solve, loaded on first use.
#include "core/module_loader.h"
#include "thermal/cholmod_module.h"

#ifndef CHAMBERCAL_CHOLMOD_MODULE_BUILD_PATH
#define CHAMBERCAL_CHOLMOD_MODULE_BUILD_PATH ""
#endif

namespace chambercal {

CholmodStatus CholmodSolveSpd(const Eigen::SparseMatrix<double>& a, const Eigen::MatrixXd& b,
                              Eigen::MatrixXd* x) {
  static const auto* const module = static_cast<const CholmodModule*>(LoadModuleTable(
      kCholmodModuleFile, "CHAMBERCAL_CHOLMOD_MODULE", CHAMBERCAL_CHOLMOD_MODULE_BUILD_PATH,
      kCholmodModuleEntry, kCholmodModuleSignature));
  return module->solve_spd(a, b, x);
}

}  // namespace chambercal
