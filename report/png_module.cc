#include "report/png_module.h"

#include <dlfcn.h>

#include <mutex>

#include "core/error.h"
#include "core/module_loader.h"

#ifndef CHAMBERCAL_PNG_MODULE_BUILD_PATH
#define CHAMBERCAL_PNG_MODULE_BUILD_PATH ""
#endif

namespace chambercal::report {
namespace {

using EncodeFn = int (*)(const unsigned char*, int, int, double, unsigned char**, size_t*, char*,
                         size_t);
using FreeFn = void (*)(unsigned char*);

constexpr const char* kModuleName = "libchambercal_png.so";

struct Module {
  EncodeFn encode = nullptr;
  FreeFn release = nullptr;
  std::string path;
  std::string error;  // why loading failed
};

Module Load() {
  Module m;
  void* handle = OpenModule(kModuleName, "CHAMBERCAL_PNG_MODULE", CHAMBERCAL_PNG_MODULE_BUILD_PATH,
                            "chambercal_png_encode", &m.error, &m.path);
  if (handle == nullptr) return m;
  m.encode = reinterpret_cast<EncodeFn>(::dlsym(handle, "chambercal_png_encode"));
  m.release = reinterpret_cast<FreeFn>(::dlsym(handle, "chambercal_png_free"));
  if (m.release == nullptr) {
    m.encode = nullptr;
    m.error = m.path + ": not a chambercal PNG module (no chambercal_png_free)";
    m.path.clear();
  }
  return m;
}

const Module& TheModule() {
  static std::once_flag once;
  static Module module;
  std::call_once(once, [] { module = Load(); });
  return module;
}

}  // namespace

std::string EncodePngWithModule(const unsigned char* rgba, int width, int height, double dpi) {
  const Module& m = TheModule();
  if (m.encode == nullptr) {
    throw Error(
        ErrorKind::kIo,
        "cannot load the PNG writer module " + std::string(kModuleName) + " (" + m.error + ")",
        "install it beside the chambercal executable or set CHAMBERCAL_PNG_MODULE");
  }
  unsigned char* bytes = nullptr;
  size_t size = 0;
  char err[512] = {0};
  if (m.encode(rgba, width, height, dpi, &bytes, &size, err, sizeof(err)) != 0) {
    throw Error(ErrorKind::kIo, std::string("PNG encoding failed: ") + err);
  }
  std::string out(reinterpret_cast<const char*>(bytes), size);
  m.release(bytes);
  return out;
}

std::string PngModulePath() { return TheModule().path; }

void PreloadPngModule() { TheModule(); }

}  // namespace chambercal::report
