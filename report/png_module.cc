#include "report/png_module.h"

#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <vector>

#include "core/error.h"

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

std::string ExecutableDir() {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : exe.parent_path().string();
}

Module Load() {
  Module m;
  std::vector<std::string> candidates;
  if (const char* env = std::getenv("CHAMBERCAL_PNG_MODULE"); env != nullptr && *env != '\0') {
    candidates.push_back(env);
  }
  const std::string exe_dir = ExecutableDir();
  if (!exe_dir.empty()) {
    candidates.push_back(exe_dir + "/" + kModuleName);
    candidates.push_back(exe_dir + "/../lib/chambercal/" + kModuleName);
  }
  if (*CHAMBERCAL_PNG_MODULE_BUILD_PATH != '\0')
    candidates.push_back(CHAMBERCAL_PNG_MODULE_BUILD_PATH);
  for (const std::string& path : candidates) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) {
      m.error += (m.error.empty() ? "" : "; ") + path + ": not found";
      continue;
    }
    void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (handle == nullptr) {
      const char* why = ::dlerror();
      m.error += (m.error.empty() ? "" : "; ") + path + ": " + (why ? why : "dlopen failed");
      continue;
    }
    m.encode = reinterpret_cast<EncodeFn>(::dlsym(handle, "chambercal_png_encode"));
    m.release = reinterpret_cast<FreeFn>(::dlsym(handle, "chambercal_png_free"));
    if (m.encode == nullptr || m.release == nullptr) {
      m.error += (m.error.empty() ? "" : "; ") + path + ": not a chambercal PNG module";
      m.encode = nullptr;
      m.release = nullptr;
      ::dlclose(handle);
      continue;
    }
    m.path = path;  // the handle stays open for the life of the process
    return m;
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
