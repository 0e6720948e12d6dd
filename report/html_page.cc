#include "report/html_page.h"

#include "report/text.h"

namespace chambercal::report {
namespace {

constexpr const char* kCss = R"css(
:root { --pass: #1b7f3b; --fail: #c62828; --muted: #6b6b6b; --rule: #d8d8d8; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", Verdana, sans-serif; color: #1a1a1a; margin: 0;
       background: #f4f4f4; font-size: 14px; line-height: 1.4; }
main { max-width: 1100px; margin: 0 auto; background: #fff; padding: 24px 32px 40px; }
header { display: flex; align-items: center; justify-content: space-between; gap: 24px;
         border-bottom: 3px solid #333; padding-bottom: 14px; margin-bottom: 10px; }
header h1 { font-size: 26px; margin: 0 0 4px; word-break: break-word; }
header .subtitle { color: #444; margin: 0; }
header .links a { margin-right: 14px; }
.badge { flex: none; min-width: 190px; text-align: center; color: #fff; border-radius: 10px;
         padding: 10px 22px; font-weight: bold; }
.badge .word { font-size: 54px; letter-spacing: 3px; line-height: 1.1; display: block; }
.badge .detail { font-size: 13px; font-weight: normal; display: block; }
.badge.pass { background: var(--pass); }
.badge.fail { background: var(--fail); }
.warnings { background: #fff4e5; border-left: 5px solid #e69f00; padding: 8px 14px; margin: 12px 0; }
.warnings li { margin: 2px 0; }
h2 { font-size: 19px; margin: 28px 0 8px; border-bottom: 1px solid var(--rule); padding-bottom: 3px; }
h3 { font-size: 15px; margin: 16px 0 6px; }
p { margin: 6px 0; }
table { border-collapse: collapse; margin: 6px 0 4px; font-size: 13px; }
th, td { border-bottom: 1px solid var(--rule); padding: 3px 10px 3px 6px; text-align: left;
         vertical-align: top; }
th { background: #efefef; font-weight: bold; }
td.pass { color: var(--pass); font-weight: bold; }
td.fail { color: var(--fail); font-weight: bold; background: #fdecec; }
td.muted { color: var(--muted); }
td.strong { font-weight: bold; white-space: nowrap; }
td { overflow-wrap: break-word; }
td.nw { white-space: nowrap; }
.note { color: #555; font-size: 12px; margin: 2px 0 10px; }
figure { margin: 14px 0 22px; }
figure img { width: 100%; height: auto; border: 1px solid #e2e2e2; }
figcaption { color: #444; font-size: 12.5px; margin-top: 4px; }
footer { color: #777; font-size: 12px; margin-top: 30px; border-top: 1px solid var(--rule);
         padding-top: 6px; }
)css";

const char* CellClassName(CellClass c) {
  switch (c) {
    case CellClass::kPass:
      return "pass";
    case CellClass::kFail:
      return "fail";
    case CellClass::kMuted:
      return "muted";
    case CellClass::kStrong:
      return "strong";
    case CellClass::kNormal:
      return "";
  }
  return "";
}

// Cells of at most this many characters are kept on one line.
constexpr size_t kNoWrapCodePoints = 24;

size_t CodePoints(const std::string& utf8) {
  size_t n = 0;
  for (unsigned char ch : utf8) n += (ch & 0xC0) != 0x80;  // count non-continuation bytes
  return n;
}

}  // namespace

std::string RenderHtmlTable(const Table& t) {
  std::string h;
  if (!t.title.empty()) h += "<h3>" + EscapeHtml(t.title) + "</h3>\n";
  h += "<table>\n";
  if (!t.header.empty()) {
    h += "<thead><tr>";
    for (const auto& c : t.header) h += "<th>" + EscapeHtml(c) + "</th>";
    h += "</tr></thead>\n";
  }
  h += "<tbody>\n";
  for (const auto& row : t.rows) {
    h += "<tr>";
    for (const Cell& c : row) {
      std::string cls = CellClassName(c.cls);
      // A short cell (a value with its unit, "-39.9 °C", "0.0303 (°/s)/√Hz")
      // never wraps, so that a long neighbour cannot break it over two lines.
      if (CodePoints(c.text) <= kNoWrapCodePoints) cls += cls.empty() ? "nw" : " nw";
      h += cls.empty() ? "<td>" : "<td class=\"" + cls + "\">";
      if (!c.href.empty()) {
        h += "<a href=\"" + EncodeUrlPath(c.href) + "\">" + EscapeHtml(c.text) + "</a>";
      } else {
        h += EscapeHtml(c.text);
      }
      h += "</td>";
    }
    h += "</tr>\n";
  }
  h += "</tbody></table>\n";
  if (!t.note.empty()) h += "<p class=\"note\">" + EscapeHtml(t.note) + "</p>\n";
  return h;
}

std::string RenderHtml(const Document& doc, const std::vector<std::string>& image_sources) {
  std::string h;
  h += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
  // Nothing but inline style and local or embedded images may load.
  h += "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
       "img-src 'self' data: file:; style-src 'unsafe-inline'\">\n";
  h += "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n";
  h += "<title>" + EscapeHtml(doc.title) + "</title>\n";
  h += "<style>" + std::string(kCss) + "</style>\n</head>\n<body>\n<main>\n";

  h += "<header>\n<div>\n<h1>" + EscapeHtml(doc.title) + "</h1>\n";
  if (!doc.subtitle.empty()) h += "<p class=\"subtitle\">" + EscapeHtml(doc.subtitle) + "</p>\n";
  if (!doc.links.empty()) {
    h += "<p class=\"links\">";
    for (const auto& [text, href] : doc.links) {
      h += "<a href=\"" + EncodeUrlPath(href) + "\">" + EscapeHtml(text) + "</a>";
    }
    h += "</p>\n";
  }
  h += "</div>\n";
  if (doc.has_verdict) {
    const char* cls = doc.pass ? "pass" : "fail";
    h += std::string("<div class=\"badge ") + cls + "\" id=\"verdict\"><span class=\"word\">" +
         (doc.pass ? "PASS" : "FAIL") + "</span><span class=\"detail\">" +
         EscapeHtml(doc.verdict_detail) + "</span></div>\n";
  }
  h += "</header>\n";

  if (!doc.warnings.empty()) {
    h += "<div class=\"warnings\"><strong>Warnings</strong><ul>\n";
    for (const auto& w : doc.warnings) h += "<li>" + EscapeHtml(w) + "</li>\n";
    h += "</ul></div>\n";
  }

  for (const Block& b : doc.blocks) {
    switch (b.kind) {
      case Block::Kind::kHeading:
        h += "<h2>" + EscapeHtml(b.text) + "</h2>\n";
        break;
      case Block::Kind::kParagraph:
        h += "<p>" + EscapeHtml(b.text) + "</p>\n";
        break;
      case Block::Kind::kTable:
        h += RenderHtmlTable(b.table);
        break;
      case Block::Kind::kPageBreak:
        break;
      case Block::Kind::kFigure: {
        if (b.figure < 0 || b.figure >= static_cast<int>(doc.figures.size())) break;
        const NamedFigure& f = doc.figures[static_cast<size_t>(b.figure)];
        const std::string& src = static_cast<size_t>(b.figure) < image_sources.size()
                                     ? image_sources[static_cast<size_t>(b.figure)]
                                     : f.file;
        const std::string src_attr = src.rfind("data:", 0) == 0 ? src : EncodeUrlPath(src);
        h += "<figure>\n<img src=\"" + src_attr + "\" alt=\"" + EscapeHtml(f.caption) + "\">\n";
        h += "<figcaption>" + EscapeHtml(f.caption) + "</figcaption>\n</figure>\n";
        break;
      }
    }
  }
  if (!doc.footer.empty()) h += "<footer>" + EscapeHtml(doc.footer) + "</footer>\n";
  h += "</main>\n</body>\n</html>\n";
  return h;
}

}  // namespace chambercal::report
