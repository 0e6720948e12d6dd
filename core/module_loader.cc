#include "core/module_loader.h"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <vector>

#include "core/error.h"

namespace chambercal {
namespace {

std::string ExecutableDir() {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : exe.parent_path().string();
}

}  // namespace

void* OpenModule(const char* file, const char* env_var, const char* build_path, const char* entry,
                 std::string* error, std::string* path) {
  std::vector<std::string> candidates;
  // Each place once: for chambercal itself the build path is the place
  // beside the executable.
  const auto add = [&candidates](std::string path) {
    if (std::find(candidates.begin(), candidates.end(), path) == candidates.end()) {
      candidates.push_back(std::move(path));
    }
  };
  if (const char* env = std::getenv(env_var); env != nullptr && *env != '\0') add(env);
  const std::string exe_dir = ExecutableDir();
  if (!exe_dir.empty()) {
    add(exe_dir + "/" + file);
    add(exe_dir + "/../lib/chambercal/" + file);
  }
  if (*build_path != '\0') add(build_path);
  error->clear();
  for (const std::string& candidate : candidates) {
    std::error_code ec;
    if (!std::filesystem::exists(candidate, ec)) {
      *error += (error->empty() ? "" : "; ") + candidate + ": not found";
      continue;
    }
    void* handle = ::dlopen(candidate.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (handle == nullptr) {
      const char* why = ::dlerror();
      *error += (error->empty() ? "" : "; ") + candidate + ": " + (why ? why : "dlopen failed");
      continue;
    }
    if (::dlsym(handle, entry) == nullptr) {
      *error +=
          (error->empty() ? "" : "; ") + candidate + ": not a chambercal module (no " + entry + ")";
      ::dlclose(handle);
      continue;
    }
    error->clear();
    if (path != nullptr) *path = candidate;
    return handle;
  }
  return nullptr;
}

const void* LoadModuleTable(const char* file, const char* env_var, const char* build_path,
                            const char* entry, uint64_t signature) {
  std::string error, path;
  void* handle = OpenModule(file, env_var, build_path, entry, &error, &path);
  if (handle == nullptr) {
    throw Error(ErrorKind::kIo, std::string("cannot load the module ") + file + " (" + error + ")",
                std::string("install it beside the chambercal executable or set ") + env_var);
  }
  using Entry = const void* (*)();
  const void* table = reinterpret_cast<Entry>(::dlsym(handle, entry))();
  if (*static_cast<const uint64_t*>(table) != signature) {
    throw Error(ErrorKind::kIo, path + " comes from another build of chambercal",
                "rebuild (make build); keep the binary and its modules together");
  }
  return table;
}

}  // namespace chambercal
