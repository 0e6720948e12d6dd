// The PNG writer: OpenImageIO, in a module loaded on first use (see
// report/png_module.h). Debian's libOpenImageIO pulls in some 260 shared
// libraries, about a second of start-up per process; linking it into the
// report library would charge that to every chambercal subcommand.
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

void SetError(char* err, size_t err_size, const std::string& message) {
  if (err == nullptr || err_size == 0) return;
  std::strncpy(err, message.c_str(), err_size - 1);
  err[err_size - 1] = '\0';
}

}  // namespace

// Encodes width x height straight-alpha RGBA8 pixels as PNG with `dpi` as
// its resolution. On success *out points at malloc'ed bytes (free with
// chambercal_png_free) and *out_size is their count; returns 0. On failure
// returns non-zero with a message in err.
extern "C" __attribute__((visibility("default"))) int chambercal_png_encode(
    const unsigned char* rgba, int width, int height, double dpi, unsigned char** out,
    size_t* out_size, char* err, size_t err_size) {
  try {
    auto writer = OIIO::ImageOutput::create("png");
    if (!writer) {
      SetError(err, err_size, "OpenImageIO has no PNG writer: " + OIIO::geterror());
      return 1;
    }
    // An opaque image (every plot: they are painted on white) is written as
    // RGB: a quarter less data to compress and no alpha channel for viewers
    // to composite.
    const size_t n = static_cast<size_t>(width) * static_cast<size_t>(height);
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
    OIIO::ImageSpec spec(width, height, opaque ? 3 : 4, OIIO::TypeDesc::UINT8);
    spec.attribute("XResolution", static_cast<float>(dpi));
    spec.attribute("YResolution", static_cast<float>(dpi));
    spec.attribute("ResolutionUnit", "inch");
    // The pixels are straight (not premultiplied) alpha, as PNG stores them:
    // without this OpenImageIO would divide them by alpha once more.
    spec.attribute("oiio:UnassociatedAlpha", 1);
    // zlib level 6 without PNG row filters (libpng's PNG_FILTER_NONE, 0x08):
    // plots are large flat areas and thin lines, which deflate finds as runs
    // anyway; the adaptive filter search of the default costs about two thirds
    // of the encoding time and on these images gives files ~10 % larger.
    spec.attribute("png:compressionLevel", 6);
    spec.attribute("png:filter", 0x08);
    std::vector<unsigned char> bytes;
    OIIO::Filesystem::IOVecOutput proxy(bytes);
    if (!writer->set_ioproxy(&proxy) || !writer->open("memory.png", spec) ||
        !writer->write_image(OIIO::TypeDesc::UINT8, opaque ? rgb.data() : rgba) ||
        !writer->close()) {
      SetError(err, err_size, "PNG encoding failed: " + writer->geterror());
      return 1;
    }
    *out = static_cast<unsigned char*>(std::malloc(bytes.size()));
    if (*out == nullptr) {
      SetError(err, err_size, "out of memory");
      return 1;
    }
    std::memcpy(*out, bytes.data(), bytes.size());
    *out_size = bytes.size();
    return 0;
  } catch (const std::exception& e) {
    SetError(err, err_size, e.what());
    return 1;
  }
}

extern "C" __attribute__((visibility("default"))) void chambercal_png_free(unsigned char* p) {
  std::free(p);
}
