#include "report/datasheet_pdf.h"

#include <cairo-pdf.h>
#include <cairo.h>

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "report/text.h"

namespace chambercal::report {
namespace {

constexpr double kBodyFont = 9;
constexpr double kTableFont = 7.6;
constexpr double kHeadingFont = 12.5;
constexpr double kTitleFont = 18;
constexpr double kCaptionFont = 7.8;
constexpr double kCellPad = 3.5;

void SetFont(cairo_t* cr, double size, bool bold = false, bool italic = false) {
  cairo_select_font_face(cr, kFontFamily,
                         italic ? CAIRO_FONT_SLANT_OBLIQUE : CAIRO_FONT_SLANT_NORMAL,
                         bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
}

void SetRgb(cairo_t* cr, const Color& c) { cairo_set_source_rgba(cr, c.r, c.g, c.b, c.a); }

double Width(cairo_t* cr, const std::string& s) {
  cairo_text_extents_t e;
  cairo_text_extents(cr, s.c_str(), &e);
  return e.x_advance;
}

double LineHeight(cairo_t* cr) {
  cairo_font_extents_t fe;
  cairo_font_extents(cr, &fe);
  return fe.ascent + fe.descent;
}

double Ascent(cairo_t* cr) {
  cairo_font_extents_t fe;
  cairo_font_extents(cr, &fe);
  return fe.ascent;
}

// Text cut to `width` with an ellipsis (whole UTF-8 characters only).
std::string Ellipsize(cairo_t* cr, const std::string& s, double width) {
  if (Width(cr, s) <= width) return s;
  std::string cut = s;
  while (!cut.empty()) {
    // Drop one UTF-8 character.
    size_t n = cut.size() - 1;
    while (n > 0 && (static_cast<unsigned char>(cut[n]) & 0xC0) == 0x80) --n;
    cut.resize(n);
    if (Width(cr, cut + "…") <= width) return cut + "…";
  }
  return "";
}

// Greedy word wrap.
std::vector<std::string> Wrap(cairo_t* cr, const std::string& text, double width) {
  std::vector<std::string> lines;
  std::string line, word;
  auto flush_word = [&]() {
    if (word.empty()) return;
    const std::string candidate = line.empty() ? word : line + " " + word;
    if (Width(cr, candidate) <= width || line.empty()) {
      line = candidate;
    } else {
      lines.push_back(line);
      line = word;
    }
    word.clear();
  };
  for (char c : text) {
    if (c == ' ' || c == '\n') {
      flush_word();
      if (c == '\n') {
        lines.push_back(line);
        line.clear();
      }
    } else {
      word += c;
    }
  }
  flush_word();
  if (!line.empty()) lines.push_back(line);
  for (auto& l : lines) l = Ellipsize(cr, l, width);
  return lines;
}

cairo_status_t AppendToString(void* closure, const unsigned char* data, unsigned int length) {
  static_cast<std::string*>(closure)->append(reinterpret_cast<const char*>(data), length);
  return CAIRO_STATUS_SUCCESS;
}

cairo_status_t Discard(void*, const unsigned char*, unsigned int) { return CAIRO_STATUS_SUCCESS; }

class Flow {
 public:
  Flow(cairo_t* cr, const Document& doc, const PdfOptions& o, int total_pages, bool draw)
      : cr_(cr), doc_(doc), o_(o), total_(total_pages), draw_(draw) {
    cairo_font_options_t* fo = cairo_font_options_create();
    cairo_font_options_set_hint_style(fo, CAIRO_HINT_STYLE_NONE);
    cairo_font_options_set_hint_metrics(fo, CAIRO_HINT_METRICS_OFF);
    cairo_set_font_options(cr_, fo);
    cairo_font_options_destroy(fo);
    left_ = o_.margin_pt;
    width_ = o_.page_width_pt - 2 * o_.margin_pt;
    bottom_ = o_.page_height_pt - o_.margin_pt;
  }

  int Run() {
    StartPage();
    TitleBlock();
    for (const Block& b : doc_.blocks) {
      switch (b.kind) {
        case Block::Kind::kHeading:
          Heading(b.text);
          break;
        case Block::Kind::kParagraph:
          Paragraph(b.text, kBodyFont, false);
          break;
        case Block::Kind::kTable:
          TableBlock(b.table);
          break;
        case Block::Kind::kFigure:
          FigureBlock(b.figure);
          break;
        case Block::Kind::kPageBreak:
          if (y_ > top_ + 1) NewPage();
          break;
      }
    }
    EndPage();
    return page_;
  }

 private:
  void StartPage() {
    ++page_;
    top_ = o_.margin_pt;
    y_ = top_;
    // Footer.
    SetFont(cr_, 7.2);
    cairo_set_source_rgb(cr_, 0.45, 0.45, 0.45);
    const double fy = o_.page_height_pt - o_.margin_pt * 0.55;
    cairo_move_to(cr_, left_, fy);
    cairo_show_text(cr_, Ellipsize(cr_, SanitizeUtf8(doc_.footer), width_ * 0.75).c_str());
    const std::string pg =
        "page " + std::to_string(page_) + " of " + std::to_string(std::max(total_, page_));
    cairo_move_to(cr_, left_ + width_ - Width(cr_, pg), fy);
    cairo_show_text(cr_, pg.c_str());
    cairo_set_line_width(cr_, 0.5);
    cairo_move_to(cr_, left_, fy - 9);
    cairo_line_to(cr_, left_ + width_, fy - 9);
    cairo_stroke(cr_);
    if (page_ > 1) {
      // Running header: unit and verdict on every page.
      SetFont(cr_, 7.6, true);
      cairo_set_source_rgb(cr_, 0.3, 0.3, 0.3);
      const std::string t = SanitizeUtf8(doc_.title);
      cairo_move_to(cr_, left_, top_ + 6);
      cairo_show_text(cr_, Ellipsize(cr_, t, width_ * 0.8).c_str());
      if (doc_.has_verdict) {
        const std::string v = doc_.pass ? "PASS" : "FAIL";
        SetRgb(cr_, doc_.pass ? PassColor() : FailColor());
        cairo_move_to(cr_, left_ + width_ - Width(cr_, v), top_ + 6);
        cairo_show_text(cr_, v.c_str());
      }
      y_ = top_ + 16;
    }
  }

  void EndPage() { cairo_show_page(cr_); }

  void NewPage() {
    EndPage();
    StartPage();
  }

  double Remaining() const { return bottom_ - y_; }

  void Ensure(double h) {
    if (h > Remaining() && y_ > top_ + 20) NewPage();
  }

  void TitleBlock() {
    const double badge_w = doc_.has_verdict ? 150 : 0, badge_h = 74;
    const double text_w = width_ - badge_w - (doc_.has_verdict ? 16 : 0);
    SetFont(cr_, kTitleFont, true);
    cairo_set_source_rgb(cr_, 0.08, 0.08, 0.08);
    double ty = y_;
    for (const auto& line : Wrap(cr_, SanitizeUtf8(doc_.title), text_w)) {
      cairo_move_to(cr_, left_, ty + Ascent(cr_));
      cairo_show_text(cr_, line.c_str());
      ty += LineHeight(cr_) + 2;
    }
    SetFont(cr_, kBodyFont);
    cairo_set_source_rgb(cr_, 0.25, 0.25, 0.25);
    ty += 3;
    for (const auto& line : Wrap(cr_, SanitizeUtf8(doc_.subtitle), text_w)) {
      cairo_move_to(cr_, left_, ty + Ascent(cr_));
      cairo_show_text(cr_, line.c_str());
      ty += LineHeight(cr_) + 1.5;
    }
    if (doc_.has_verdict) {
      const double bx = left_ + width_ - badge_w, by = y_;
      const double r = 9;
      cairo_new_sub_path(cr_);
      cairo_arc(cr_, bx + badge_w - r, by + r, r, -M_PI / 2, 0);
      cairo_arc(cr_, bx + badge_w - r, by + badge_h - r, r, 0, M_PI / 2);
      cairo_arc(cr_, bx + r, by + badge_h - r, r, M_PI / 2, M_PI);
      cairo_arc(cr_, bx + r, by + r, r, M_PI, 1.5 * M_PI);
      cairo_close_path(cr_);
      SetRgb(cr_, doc_.pass ? PassColor() : FailColor());
      cairo_fill(cr_);
      cairo_set_source_rgb(cr_, 1, 1, 1);
      SetFont(cr_, 36, true);
      const std::string word = doc_.pass ? "PASS" : "FAIL";
      cairo_move_to(cr_, bx + (badge_w - Width(cr_, word)) / 2, by + 44);
      cairo_show_text(cr_, word.c_str());
      SetFont(cr_, 8);
      const std::string d = Ellipsize(cr_, SanitizeUtf8(doc_.verdict_detail), badge_w - 12);
      cairo_move_to(cr_, bx + (badge_w - Width(cr_, d)) / 2, by + 62);
      cairo_show_text(cr_, d.c_str());
    }
    y_ = std::max(ty, y_ + (doc_.has_verdict ? badge_h : 0)) + 8;
    cairo_set_source_rgb(cr_, 0.2, 0.2, 0.2);
    cairo_set_line_width(cr_, 1.6);
    cairo_move_to(cr_, left_, y_);
    cairo_line_to(cr_, left_ + width_, y_);
    cairo_stroke(cr_);
    y_ += 8;
    if (!doc_.warnings.empty()) {
      SetFont(cr_, kBodyFont);
      std::vector<std::string> lines;
      for (const auto& w : doc_.warnings) {
        for (const auto& l : Wrap(cr_, "• " + SanitizeUtf8(w), width_ - 16)) lines.push_back(l);
      }
      const double lh = LineHeight(cr_) + 1.5;
      const double h = lh * static_cast<double>(lines.size()) + 10 + lh;
      cairo_rectangle(cr_, left_, y_, width_, h);
      cairo_set_source_rgb(cr_, 1.0, 0.957, 0.898);
      cairo_fill(cr_);
      cairo_rectangle(cr_, left_, y_, 3.5, h);
      cairo_set_source_rgb(cr_, 0.9, 0.62, 0);
      cairo_fill(cr_);
      SetFont(cr_, kBodyFont, true);
      cairo_set_source_rgb(cr_, 0.1, 0.1, 0.1);
      double ly = y_ + 5;
      cairo_move_to(cr_, left_ + 10, ly + Ascent(cr_));
      cairo_show_text(cr_, "Warnings");
      ly += lh;
      SetFont(cr_, kBodyFont);
      for (const auto& l : lines) {
        cairo_move_to(cr_, left_ + 10, ly + Ascent(cr_));
        cairo_show_text(cr_, l.c_str());
        ly += lh;
      }
      y_ += h + 8;
    }
  }

  void Heading(const std::string& text) {
    SetFont(cr_, kHeadingFont, true);
    const double h = LineHeight(cr_) + 8;
    Ensure(h + 90);  // keep a heading with the start of what follows
    y_ += 6;
    cairo_set_source_rgb(cr_, 0.08, 0.08, 0.08);
    cairo_move_to(cr_, left_, y_ + Ascent(cr_));
    cairo_show_text(cr_, Ellipsize(cr_, SanitizeUtf8(text), width_).c_str());
    y_ += LineHeight(cr_) + 2;
    cairo_set_source_rgb(cr_, 0.75, 0.75, 0.75);
    cairo_set_line_width(cr_, 0.6);
    cairo_move_to(cr_, left_, y_);
    cairo_line_to(cr_, left_ + width_, y_);
    cairo_stroke(cr_);
    y_ += 5;
  }

  void Paragraph(const std::string& text, double size, bool italic) {
    SetFont(cr_, size, false, italic);
    const double lh = LineHeight(cr_) + 1.5;
    for (const auto& line : Wrap(cr_, SanitizeUtf8(text), width_)) {
      Ensure(lh);
      cairo_set_source_rgb(cr_, italic ? 0.3 : 0.1, italic ? 0.3 : 0.1, italic ? 0.3 : 0.1);
      cairo_move_to(cr_, left_, y_ + Ascent(cr_));
      cairo_show_text(cr_, line.c_str());
      y_ += lh;
    }
    y_ += 4;
  }

  std::vector<double> ColumnWidths(const Table& t) {
    const size_t n = std::max(t.header.size(), t.rows.empty() ? 0 : t.rows[0].size());
    std::vector<double> w(n, 0);
    if (!t.pdf_weights.empty() && t.pdf_weights.size() == n) {
      double sum = 0;
      for (double v : t.pdf_weights) sum += v;
      for (size_t i = 0; i < n; ++i) w[i] = width_ * t.pdf_weights[i] / sum;
      return w;
    }
    SetFont(cr_, kTableFont, true);
    for (size_t i = 0; i < t.header.size(); ++i) {
      w[i] = std::max(w[i], Width(cr_, SanitizeUtf8(t.header[i])) + 2 * kCellPad);
    }
    for (const auto& row : t.rows) {
      for (size_t i = 0; i < row.size() && i < n; ++i) {
        SetFont(cr_, kTableFont,
                row[i].cls != CellClass::kNormal && row[i].cls != CellClass::kMuted);
        w[i] = std::max(w[i], Width(cr_, SanitizeUtf8(row[i].text)) + 2 * kCellPad);
      }
    }
    double total = 0;
    for (double v : w) total += v;
    if (total > width_) {
      // Cap the widest columns at a common width c with sum(min(w_i, c)) = width.
      std::vector<double> sorted = w;
      std::sort(sorted.begin(), sorted.end());
      double lo = 0, hi = sorted.back();
      for (int it = 0; it < 50; ++it) {
        const double c = (lo + hi) / 2;
        double s = 0;
        for (double v : w) s += std::min(v, c);
        (s > width_ ? hi : lo) = c;
      }
      for (double& v : w) v = std::min(v, lo);
    } else if (total > 0.55 * width_) {
      for (double& v : w) v *= width_ / total;
    }
    return w;
  }

  void TableHeader(const Table& t, const std::vector<double>& w, double row_h) {
    double x = left_;
    cairo_rectangle(cr_, left_, y_, Sum(w), row_h);
    cairo_set_source_rgb(cr_, 0.92, 0.92, 0.92);
    cairo_fill(cr_);
    SetFont(cr_, kTableFont, true);
    cairo_set_source_rgb(cr_, 0.1, 0.1, 0.1);
    for (size_t i = 0; i < t.header.size() && i < w.size(); ++i) {
      const std::string s = Ellipsize(cr_, SanitizeUtf8(t.header[i]), w[i] - 2 * kCellPad);
      cairo_move_to(cr_, x + kCellPad, y_ + (row_h + Ascent(cr_)) / 2 - 1);
      cairo_show_text(cr_, s.c_str());
      x += w[i];
    }
    y_ += row_h;
  }

  static double Sum(const std::vector<double>& w) {
    double s = 0;
    for (double v : w) s += v;
    return s;
  }

  void TableBlock(const Table& t) {
    const std::vector<double> w = ColumnWidths(t);
    SetFont(cr_, kTableFont);
    const double row_h = LineHeight(cr_) + 4.5;
    SetFont(cr_, kBodyFont, true);
    const double title_h = t.title.empty() ? 0 : LineHeight(cr_) + 4;
    const size_t first_rows = std::min<size_t>(t.rows.size(), 3);
    Ensure(title_h + row_h * static_cast<double>(1 + first_rows) + 4);
    auto title = [&](bool continued) {
      if (t.title.empty()) return;
      SetFont(cr_, kBodyFont, true);
      cairo_set_source_rgb(cr_, 0.1, 0.1, 0.1);
      cairo_move_to(cr_, left_, y_ + Ascent(cr_));
      const std::string s = SanitizeUtf8(t.title) + (continued ? " (continued)" : "");
      cairo_show_text(cr_, Ellipsize(cr_, s, width_).c_str());
      y_ += title_h;
    };
    title(false);
    if (!t.header.empty()) TableHeader(t, w, row_h);
    for (size_t r = 0; r < t.rows.size(); ++r) {
      if (row_h > Remaining()) {
        NewPage();
        title(true);
        if (!t.header.empty()) TableHeader(t, w, row_h);
      }
      double x = left_;
      const auto& row = t.rows[r];
      for (size_t i = 0; i < row.size() && i < w.size(); ++i) {
        const Cell& c = row[i];
        if (c.cls == CellClass::kFail) {
          cairo_rectangle(cr_, x, y_, w[i], row_h);
          cairo_set_source_rgb(cr_, 0.992, 0.925, 0.925);
          cairo_fill(cr_);
        }
        const bool bold =
            c.cls == CellClass::kPass || c.cls == CellClass::kFail || c.cls == CellClass::kStrong;
        SetFont(cr_, kTableFont, bold);
        switch (c.cls) {
          case CellClass::kPass:
            SetRgb(cr_, PassColor());
            break;
          case CellClass::kFail:
            SetRgb(cr_, FailColor());
            break;
          case CellClass::kMuted:
            cairo_set_source_rgb(cr_, 0.45, 0.45, 0.45);
            break;
          default:
            cairo_set_source_rgb(cr_, 0.1, 0.1, 0.1);
        }
        const std::string s = Ellipsize(cr_, SanitizeUtf8(c.text), w[i] - 2 * kCellPad);
        cairo_move_to(cr_, x + kCellPad, y_ + (row_h + Ascent(cr_)) / 2 - 1);
        cairo_show_text(cr_, s.c_str());
        x += w[i];
      }
      y_ += row_h;
      cairo_set_source_rgb(cr_, 0.85, 0.85, 0.85);
      cairo_set_line_width(cr_, 0.4);
      cairo_move_to(cr_, left_, y_);
      cairo_line_to(cr_, left_ + Sum(w), y_);
      cairo_stroke(cr_);
    }
    y_ += 3;
    if (!t.note.empty()) Paragraph(t.note, kCaptionFont, true);
    y_ += 5;
  }

  void FigureBlock(int index) {
    if (index < 0 || index >= static_cast<int>(doc_.figures.size())) return;
    const NamedFigure& f = doc_.figures[static_cast<size_t>(index)];
    SetFont(cr_, kCaptionFont, false, true);
    const std::vector<std::string> caption = Wrap(cr_, SanitizeUtf8(f.caption), width_);
    const double cap_h = (LineHeight(cr_) + 1.5) * static_cast<double>(caption.size()) + 6;
    double scale = width_ / f.width_pt;
    double h = f.height_pt * scale;
    const double page_room = bottom_ - (o_.margin_pt + 16) - cap_h;
    if (h > page_room) {
      scale *= page_room / h;
      h = page_room;
    }
    Ensure(h + cap_h);
    if (draw_) {
      cairo_save(cr_);
      const double fw = f.width_pt * scale;
      cairo_translate(cr_, left_ + (width_ - fw) / 2, y_);
      cairo_scale(cr_, scale, scale);
      f.figure.Draw(cr_, 0, 0, f.width_pt, f.height_pt);
      cairo_restore(cr_);
    }
    y_ += h + 2;
    SetFont(cr_, kCaptionFont, false, true);
    cairo_set_source_rgb(cr_, 0.3, 0.3, 0.3);
    for (const auto& line : caption) {
      cairo_move_to(cr_, left_, y_ + Ascent(cr_));
      cairo_show_text(cr_, line.c_str());
      y_ += LineHeight(cr_) + 1.5;
    }
    y_ += 8;
  }

  cairo_t* cr_;
  const Document& doc_;
  const PdfOptions& o_;
  int total_;
  bool draw_;
  int page_ = 0;
  double left_ = 0, width_ = 0, top_ = 0, bottom_ = 0, y_ = 0;
};

int RenderPass(const Document& doc, const PdfOptions& o, int total, bool draw, std::string* out) {
  cairo_surface_t* surface = out != nullptr
                                 ? cairo_pdf_surface_create_for_stream(
                                       AppendToString, out, o.page_width_pt, o.page_height_pt)
                                 : cairo_pdf_surface_create_for_stream(
                                       Discard, nullptr, o.page_width_pt, o.page_height_pt);
  // Deterministic output: a fixed creation date instead of the current time.
  cairo_pdf_surface_set_metadata(surface, CAIRO_PDF_METADATA_CREATE_DATE, "2000-01-01T00:00:00Z");
  cairo_pdf_surface_set_metadata(surface, CAIRO_PDF_METADATA_TITLE,
                                 SanitizeUtf8(doc.title).c_str());
  cairo_pdf_surface_set_metadata(surface, CAIRO_PDF_METADATA_CREATOR, "chambercal report");
  cairo_t* cr = cairo_create(surface);
  Flow flow(cr, doc, o, total, draw);
  const int pages = flow.Run();
  const cairo_status_t status = cairo_status(cr);
  cairo_destroy(cr);
  cairo_surface_finish(surface);
  const cairo_status_t sstatus = cairo_surface_status(surface);
  cairo_surface_destroy(surface);
  if (status != CAIRO_STATUS_SUCCESS || sstatus != CAIRO_STATUS_SUCCESS) {
    throw Error(ErrorKind::kInternal,
                std::string("PDF rendering failed: ") +
                    cairo_status_to_string(status != CAIRO_STATUS_SUCCESS ? status : sstatus));
  }
  return pages;
}

}  // namespace

std::string RenderPdf(const Document& doc, const PdfOptions& options, int* pages) {
  // Pass 1 lays out without drawing figures, to know the page count for
  // "page n of N"; pass 2 draws. Both lay out identically.
  const int total = RenderPass(doc, options, 0, false, nullptr);
  std::string bytes;
  const int n = RenderPass(doc, options, total, true, &bytes);
  if (pages != nullptr) *pages = n;
  return bytes;
}

}  // namespace chambercal::report
