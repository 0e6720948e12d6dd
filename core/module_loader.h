// Run-time loading of chambercal's modules: shared objects built beside the
// binary that wrap the libraries only some stages need, so that every other
// stage starts without mapping them (on the benchmark machine each page
// fault of the dynamic loader costs 10-12 us):
//   libchambercal_png.so     OpenImageIO (some 260 libraries), report/
//   libchambercal_ipopt.so   Ipopt, MUMPS, BLAS/LAPACK, Fortran runtime, fit/
//   libchambercal_cholmod.so CHOLMOD and its orderings, thermal/
// Each is dlopen()ed the first time it is needed and stays loaded.
#pragma once

#include <cstdint>
#include <string>

namespace chambercal {

// Opens the module `file`, looked for in order at
//   $<env_var> (a path to the module), when set and not empty;
//   <folder of the executable>/<file>;
//   <folder of the executable>/../lib/chambercal/<file>;
//   build_path (the module in the build tree, for binaries built elsewhere in
//   it, such as the tests; "" for none).
// Returns the handle of the first that loads and has the symbol `entry`
// (kept open for the life of the process; its path in *path when not null),
// or nullptr with *error listing every place tried and why it failed.
void* OpenModule(const char* file, const char* env_var, const char* build_path, const char* entry,
                 std::string* error, std::string* path = nullptr);

// For modules whose entry point `entry` returns their table of functions,
// which starts with a uint64_t signature of the types it was built with:
// OpenModule, then that table. Throws Error(kIo) with OpenModule's reasons
// when the module cannot be loaded, and when its signature is not
// `signature` (a module of another build).
const void* LoadModuleTable(const char* file, const char* env_var, const char* build_path,
                            const char* entry, uint64_t signature);

}  // namespace chambercal
