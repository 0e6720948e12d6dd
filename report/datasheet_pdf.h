// PDF rendering of a report Document with cairo's PDF surface: A4 pages,
// the verdict badge on page 1, tables that continue across pages with their
// header repeated, and the figures drawn as vector graphics by the same code
// that rasterises the PNGs.
#pragma once

#include <string>

#include "report/document.h"

namespace chambercal::report {

struct PdfOptions {
  double page_width_pt = 595.276;  // A4 portrait
  double page_height_pt = 841.89;
  double margin_pt = 40;  // all four sides; the footer sits in the bottom margin
};

// The PDF bytes of `doc`; *pages (if non-null) receives the page count.
// Output is deterministic (no creation date). Throws chambercal::Error
// (kInternal) if cairo fails.
std::string RenderPdf(const Document& doc, const PdfOptions& options, int* pages = nullptr);

}  // namespace chambercal::report
