#include "report/cairo_api.h"

#include <dlfcn.h>

#include <mutex>
#include <string>

#include "core/error.h"

#ifndef CHAMBERCAL_CAIRO_BUILD_PATH
#define CHAMBERCAL_CAIRO_BUILD_PATH ""
#endif

namespace chambercal::report {
namespace {

struct Loaded {
  CairoApi api;
  std::string error;  // why loading failed; empty once loaded
};

Loaded Load() {
  Loaded out;
  // The soname first (what the system's loader would pick), then the file
  // the build linked its tests against.
  void* handle = nullptr;
  for (const char* name : {"libcairo.so.2", CHAMBERCAL_CAIRO_BUILD_PATH}) {
    if (*name == '\0') continue;
    handle = ::dlopen(name, RTLD_NOW | RTLD_LOCAL);
    if (handle != nullptr) break;
    const char* why = ::dlerror();
    out.error += (out.error.empty() ? "" : "; ") + std::string(why ? why : name);
  }
  if (handle == nullptr) return out;
  std::string missing;
#define CHAMBERCAL_CAIRO_BIND(name)                                                \
  out.api.name = reinterpret_cast<decltype(&::name)>(::dlsym(handle, #name));      \
  if (out.api.name == nullptr) missing += (missing.empty() ? "" : ", ") + std::string(#name);
  CHAMBERCAL_CAIRO_FUNCTIONS(CHAMBERCAL_CAIRO_BIND)
#undef CHAMBERCAL_CAIRO_BIND
  if (!missing.empty()) {
    out.error = "libcairo lacks " + missing;
    ::dlclose(handle);
    return out;
  }
  out.error.clear();  // the handle stays open for the life of the process
  return out;
}

}  // namespace

const CairoApi& Cairo() {
  static std::once_flag once;
  static Loaded loaded;
  std::call_once(once, [] { loaded = Load(); });
  if (!loaded.error.empty()) {
    throw Error(ErrorKind::kIo, "cannot load cairo, which draws the plots (" + loaded.error + ")",
                "install the cairo library (Debian: apt-get install libcairo2)");
  }
  return loaded.api;
}

}  // namespace chambercal::report
