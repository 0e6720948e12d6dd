// HTML rendering of a report Document: one self-contained page (inline CSS,
// no scripts, no network: a Content-Security-Policy forbids anything else),
// every text from the data escaped.
#pragma once

#include <string>
#include <vector>

#include "report/document.h"

namespace chambercal::report {

// `image_sources[i]` is the src of figure i: a file name beside the page or a
// "data:image/png;base64,..." URI. File names are percent-encoded; data URIs
// are used as given.
std::string RenderHtml(const Document& doc, const std::vector<std::string>& image_sources);

// One table as HTML (used by RenderHtml; exposed for tests).
std::string RenderHtmlTable(const Table& table);

}  // namespace chambercal::report
