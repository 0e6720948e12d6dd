// The cairo functions the report draws with, bound at run time.
//
// The chambercal executable does not link cairo: cairo's shared libraries
// (pixman, fontconfig, freetype, libpng, the X11 and xcb client libraries,
// some 20 in all) took 3.7 ms of every subcommand's start-up on the
// benchmark machine, where mapping a library's pages is slow. Cairo() loads
// libcairo on first use, so only the stages that draw (report, fleet) pay
// for it. Call sites read Cairo().cairo_move_to(cr, x, y).
#pragma once

#include <cairo-pdf.h>
#include <cairo.h>

// Every cairo function the report calls; a new one is added here.
#define CHAMBERCAL_CAIRO_FUNCTIONS(X) \
  X(cairo_arc) \
  X(cairo_clip) \
  X(cairo_close_path) \
  X(cairo_create) \
  X(cairo_destroy) \
  X(cairo_fill) \
  X(cairo_fill_preserve) \
  X(cairo_font_extents) \
  X(cairo_font_options_create) \
  X(cairo_font_options_destroy) \
  X(cairo_font_options_set_antialias) \
  X(cairo_font_options_set_hint_metrics) \
  X(cairo_font_options_set_hint_style) \
  X(cairo_image_surface_create) \
  X(cairo_image_surface_get_data) \
  X(cairo_image_surface_get_stride) \
  X(cairo_line_to) \
  X(cairo_move_to) \
  X(cairo_new_path) \
  X(cairo_new_sub_path) \
  X(cairo_paint) \
  X(cairo_pdf_surface_create_for_stream) \
  X(cairo_pdf_surface_set_metadata) \
  X(cairo_rectangle) \
  X(cairo_restore) \
  X(cairo_rotate) \
  X(cairo_save) \
  X(cairo_scale) \
  X(cairo_select_font_face) \
  X(cairo_set_antialias) \
  X(cairo_set_dash) \
  X(cairo_set_font_options) \
  X(cairo_set_font_size) \
  X(cairo_set_line_cap) \
  X(cairo_set_line_join) \
  X(cairo_set_line_width) \
  X(cairo_set_source_rgb) \
  X(cairo_set_source_rgba) \
  X(cairo_show_page) \
  X(cairo_show_text) \
  X(cairo_status) \
  X(cairo_status_to_string) \
  X(cairo_stroke) \
  X(cairo_surface_destroy) \
  X(cairo_surface_finish) \
  X(cairo_surface_flush) \
  X(cairo_surface_status) \
  X(cairo_text_extents) \
  X(cairo_translate)

namespace chambercal::report {

struct CairoApi {
#define CHAMBERCAL_CAIRO_SLOT(name) decltype(&::name) name = nullptr;
  CHAMBERCAL_CAIRO_FUNCTIONS(CHAMBERCAL_CAIRO_SLOT)
#undef CHAMBERCAL_CAIRO_SLOT
};

// The functions of libcairo, loaded on the first call (thread-safe). Throws
// chambercal::Error (kIo) naming the library and the missing piece when it
// cannot be loaded.
const CairoApi& Cairo();

}  // namespace chambercal::report
