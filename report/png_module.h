// Loader of the OpenImageIO PNG writer module (report/oiio_png_module.cc).
//
// The module is dlopen()ed on the first EncodePng() call, so that programs
// linking the report library start without loading OpenImageIO and its
// dependencies. It is looked for, in order, at:
//   $CHAMBERCAL_PNG_MODULE (a path to the module);
//   <folder of the executable>/libchambercal_png.so;
//   <folder of the executable>/../lib/chambercal/libchambercal_png.so;
//   the module's path in the build tree (compiled in).
#pragma once

#include <string>

namespace chambercal::report {

// PNG bytes of width x height straight-alpha RGBA8 pixels. Throws
// chambercal::Error (kIo) when the module cannot be loaded or encoding fails.
std::string EncodePngWithModule(const unsigned char* rgba, int width, int height, double dpi);

// Path of the loaded module ("" before the first successful load).
std::string PngModulePath();

// Loads the module now (once per process; thread-safe) so that a later
// EncodePngWithModule() does not pay for it. Never throws: a module that
// cannot be loaded is reported by EncodePngWithModule().
void PreloadPngModule();

}  // namespace chambercal::report
