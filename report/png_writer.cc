// EncodePng (report/plot.h): the plots' PNG files, written with libpng (which
// cairo already loads). Only this file of the report includes png.h.
#include <png.h>

#include <csetjmp>
#include <cstdio>
#include <string>
#include <vector>

#include "core/error.h"
#include "report/plot.h"

namespace chambercal::report {
namespace {

struct ErrorText {
  char text[256] = "";
};

void AppendBytes(png_structp png, png_bytep data, png_size_t size) {
  auto* out = static_cast<std::string*>(png_get_io_ptr(png));
  bool appended = true;
  try {
    out->append(reinterpret_cast<const char*>(data), size);
  } catch (const std::bad_alloc&) {
    appended = false;
  }
  if (!appended) png_error(png, "out of memory");  // longjmp: after the handler
}

// libpng reports errors by longjmp back into Encode(); warnings are dropped
// (libraries do not print).
void OnError(png_structp png, png_const_charp message) {
  auto* error = static_cast<ErrorText*>(png_get_error_ptr(png));
  std::snprintf(error->text, sizeof(error->text), "%s", message);
  png_longjmp(png, 1);
}
void OnWarning(png_structp, png_const_charp) {}

// Appends to *out the PNG of width x height 8-bit pixels with `channels` 3
// (RGB) or 4 (straight RGBA), rows without filter, zlib level 6, and the
// resolution `dpi` in a pHYs chunk. Only C objects live in this frame, which
// libpng's errors leave by longjmp.
bool Encode(const unsigned char* pixels, int width, int height, int channels, double dpi,
            std::string* out, ErrorText* error) {
  png_structp png =
      png_create_write_struct(PNG_LIBPNG_VER_STRING, error, OnError, OnWarning);
  if (png == nullptr) {
    std::snprintf(error->text, sizeof(error->text), "libpng cannot start");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (info == nullptr || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, out, AppendBytes, nullptr);
  png_set_compression_level(png, 6);
  // Plots are large flat areas and thin lines, which deflate finds as runs
  // anyway; libpng's adaptive filter search costs most of the encoding time
  // and gives these images larger files.
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_NONE);
  png_set_IHDR(png, info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), 8,
               channels == 4 ? PNG_COLOR_TYPE_RGB_ALPHA : PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  // The chunks and the rounding of the resolution OpenImageIO wrote before,
  // so that the files stay the same.
  png_set_oFFs(png, info, 0, 0, PNG_OFFSET_PIXEL);
  const auto per_meter = static_cast<png_uint_32>(static_cast<float>(dpi) * (100.0 / 2.54));
  png_set_pHYs(png, info, per_meter, per_meter, PNG_RESOLUTION_METER);
  png_write_info(png, info);
  const size_t row_bytes = static_cast<size_t>(width) * static_cast<size_t>(channels);
  for (int y = 0; y < height; ++y) {
    png_write_row(png, pixels + static_cast<size_t>(y) * row_bytes);
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

std::string EncodePng(const RgbaImage& image, double dpi) {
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
  std::string out;
  ErrorText error;
  if (!Encode(opaque ? rgb.data() : rgba, image.width, image.height, opaque ? 3 : 4, dpi, &out,
              &error)) {
    throw Error(ErrorKind::kIo, std::string("PNG encoding failed: ") + error.text);
  }
  return out;
}

}  // namespace chambercal::report
