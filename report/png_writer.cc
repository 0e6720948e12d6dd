// EncodePng (report/plot.h): the plots' PNG files, written with OpenImageIO.
// Only this file of the report includes OpenImageIO headers.
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <string>
#include <vector>

#include "core/error.h"
#include "report/plot.h"

namespace chambercal::report {

std::string EncodePng(const RgbaImage& image, double dpi) {
  auto writer = OIIO::ImageOutput::create("png");
  if (!writer) {
    throw Error(ErrorKind::kIo,
                "PNG encoding failed: OpenImageIO has no PNG writer: " + OIIO::geterror());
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
  OIIO::ImageSpec spec(image.width, image.height, opaque ? 3 : 4, OIIO::TypeDesc::UINT8);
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
      !writer->write_image(OIIO::TypeDesc::UINT8, opaque ? rgb.data() : rgba) || !writer->close()) {
    throw Error(ErrorKind::kIo, "PNG encoding failed: " + writer->geterror());
  }
  return std::string(bytes.begin(), bytes.end());
}

}  // namespace chambercal::report
