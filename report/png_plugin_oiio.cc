// libchambercal_png.so: the plots' PNG encoder, OpenImageIO behind a C
// function that report/png_writer.cc loads on the first PNG (why: the note in
// report/CMakeLists.txt). Only C types cross the boundary; a change of the
// function's parameters is a new name (_v2), declared again in png_writer.cc.
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <cstddef>
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

namespace {

int Fail(char* error, size_t error_size, const std::string& message) {
  if (error_size > 0) std::snprintf(error, error_size, "%s", message.c_str());
  return 1;
}

}  // namespace

// Encodes width x height 8-bit pixels of `channels` 3 (RGB) or 4 (straight
// RGBA), rows top to bottom, as PNG with the resolution `dpi`, and hands the
// file's bytes to sink(ctx, bytes, size) in one call. Returns 0, or non-zero
// with a message in error[0, error_size).
extern "C" __attribute__((visibility("default"))) int chambercal_encode_png_v1(
    const unsigned char* pixels, int width, int height, int channels, double dpi,
    void (*sink)(void* ctx, const char* bytes, size_t size), void* ctx, char* error,
    size_t error_size) {
  try {
    auto writer = OIIO::ImageOutput::create("png");
    if (!writer) {
      return Fail(error, error_size, "OpenImageIO has no PNG writer: " + OIIO::geterror());
    }
    OIIO::ImageSpec spec(width, height, channels, OIIO::TypeDesc::UINT8);
    spec.attribute("XResolution", static_cast<float>(dpi));
    spec.attribute("YResolution", static_cast<float>(dpi));
    spec.attribute("ResolutionUnit", "inch");
    // The pixels are straight (not premultiplied) alpha, as PNG stores them:
    // without this OpenImageIO would divide them by alpha once more.
    spec.attribute("oiio:UnassociatedAlpha", 1);
    // zlib level 6 without PNG row filters (libpng's PNG_FILTER_NONE, 0x08):
    // plots are large flat areas and thin lines, which deflate finds as runs
    // anyway, and the default adaptive filter search is most of the encoding
    // time while giving these images larger files.
    spec.attribute("png:compressionLevel", 6);
    spec.attribute("png:filter", 0x08);
    std::vector<unsigned char> bytes;
    OIIO::Filesystem::IOVecOutput proxy(bytes);
    if (!writer->set_ioproxy(&proxy) || !writer->open("memory.png", spec) ||
        !writer->write_image(OIIO::TypeDesc::UINT8, pixels) || !writer->close()) {
      return Fail(error, error_size, writer->geterror());
    }
    sink(ctx, reinterpret_cast<const char*>(bytes.data()), bytes.size());
    return 0;
  } catch (const std::exception& e) {
    return Fail(error, error_size, e.what());
  }
}
