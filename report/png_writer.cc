// EncodePng (report/plot.h): the plots' PNG files, written with OpenImageIO
// in the module libchambercal_png.so (report/png_plugin_oiio.cc), loaded on
// the first PNG so that the other stages start without OpenImageIO.
#include <dlfcn.h>

#include <algorithm>
#include <filesystem>
#include <new>
#include <string>
#include <vector>

#include "core/error.h"
#include "report/plot.h"

namespace chambercal::report {
namespace {

// chambercal_encode_png_v1 of report/png_plugin_oiio.cc.
using EncodePngV1 = int (*)(const unsigned char* pixels, int width, int height, int channels,
                            double dpi, void (*sink)(void* ctx, const char* bytes, size_t size),
                            void* ctx, char* error, size_t error_size);
constexpr const char* kModule = "libchambercal_png.so";
constexpr const char* kEntry = "chambercal_encode_png_v1";

struct Encoder {
  EncodePngV1 encode = nullptr;
  std::string tried;  // when encode is null: every place tried and why it failed
};

// The module is looked for, in this order, beside the executable, in
// <folder of the executable>/../lib/chambercal (the install layout) and at its
// place in the build tree (for test binaries in other build folders).
Encoder LoadEncoder() {
  std::vector<std::string> places;
  std::error_code ec;
  const std::filesystem::path exe_dir =
      std::filesystem::read_symlink("/proc/self/exe", ec).parent_path();
  if (!ec) {
    places.push_back((exe_dir / kModule).string());
    places.push_back((exe_dir / "../lib/chambercal" / kModule).string());
  }
  if (std::find(places.begin(), places.end(), CHAMBERCAL_PNG_PLUGIN_BUILD_PATH) == places.end()) {
    places.push_back(CHAMBERCAL_PNG_PLUGIN_BUILD_PATH);
  }
  Encoder encoder;
  for (const std::string& place : places) {
    std::string why;
    if (!std::filesystem::exists(place, ec)) {
      why = "not found";
    } else if (void* handle = ::dlopen(place.c_str(), RTLD_NOW | RTLD_LOCAL); handle == nullptr) {
      why = ::dlerror();
    } else if (void* entry = ::dlsym(handle, kEntry); entry == nullptr) {
      why = std::string("no ") + kEntry + " (a module of another chambercal version)";
      ::dlclose(handle);
    } else {
      encoder.encode = reinterpret_cast<EncodePngV1>(entry);
      return encoder;
    }
    encoder.tried += (encoder.tried.empty() ? "" : "; ") + place + ": " + why;
  }
  return encoder;
}

struct Sink {
  std::string bytes;
  bool out_of_memory = false;
};

void Append(void* ctx, const char* bytes, size_t size) {
  auto* sink = static_cast<Sink*>(ctx);
  try {
    sink->bytes.append(bytes, size);
  } catch (const std::bad_alloc&) {
    sink->out_of_memory = true;  // no exception may cross the module's C function
  }
}

}  // namespace

std::string EncodePng(const RgbaImage& image, double dpi) {
  static const Encoder encoder = LoadEncoder();  // once, on the first PNG
  if (encoder.encode == nullptr) {
    throw Error(ErrorKind::kIo,
                std::string("cannot load the PNG writer ") + kModule + " (" + encoder.tried + ")",
                std::string("install ") + kModule +
                    " beside the chambercal executable or in <its folder>/../lib/chambercal");
  }
  // An opaque image (every plot: they are painted on white) is written as
  // RGB: a quarter less data to compress and no alpha channel for viewers
  // to composite.
  const unsigned char* rgba = image.pixels.data();
  const size_t n = static_cast<size_t>(image.width) * static_cast<size_t>(image.height);
  bool opaque = true;
  for (size_t i = 0; i < n && opaque; ++i) opaque = rgba[4 * i + 3] == 255;
  std::vector<unsigned char> rgb;
  if (opaque) {
    rgb.resize(3 * n);
    for (size_t i = 0; i < n; ++i) {
      rgb[3 * i + 0] = rgba[4 * i + 0];
      rgb[3 * i + 1] = rgba[4 * i + 1];
      rgb[3 * i + 2] = rgba[4 * i + 2];
    }
  }
  Sink sink;
  char error[512] = "";
  if (encoder.encode(opaque ? rgb.data() : rgba, image.width, image.height, opaque ? 3 : 4, dpi,
                     Append, &sink, error, sizeof(error)) != 0) {
    throw Error(ErrorKind::kIo, std::string("PNG encoding failed: ") + error);
  }
  if (sink.out_of_memory) throw std::bad_alloc();
  return std::move(sink.bytes);
}

}  // namespace chambercal::report
