// The table between SolveLeastSquares (least_squares.cc, in every binary)
// and the Ipopt module (ipopt_module.cc, built as libchambercal_ipopt.so and
// loaded on first use, see core/module_loader.h). Only this module includes
// Ipopt headers or links Ipopt.
#pragma once

#include <cstdint>
#include <vector>

#include "fit/least_squares.h"

namespace chambercal {

struct IpoptModule {
  // kIpoptModuleSignature of the module's build, first: LoadModuleTable
  // refuses a module whose types would not match the binary's.
  uint64_t signature;
  // Solves `problem` (checked by the caller) from the start point in `x`,
  // overwriting it with the solution; fills every field of `summary` but
  // derivative_check_errors. Reports solver failures in the summary; throws
  // nothing but std::bad_alloc.
  void (*solve)(const SolverOptions& options, const LeastSquaresProblem& problem,
                std::vector<double>* x, SolverSummary* summary);
};

inline constexpr uint64_t kIpoptModuleSignature =
    (uint64_t{1} << 48) | (uint64_t{sizeof(SolverOptions)} << 32) |
    (uint64_t{sizeof(LeastSquaresProblem)} << 16) | uint64_t{sizeof(SolverSummary)};
inline constexpr char kIpoptModuleFile[] = "libchambercal_ipopt.so";
inline constexpr char kIpoptModuleEntry[] = "chambercal_ipopt_module_v1";

}  // namespace chambercal
