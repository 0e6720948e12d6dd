#include "report/plot.h"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

#include "core/atomic_file.h"
#include "core/error.h"
#include "report/text.h"

namespace chambercal::report {
namespace {

// Type sizes [pt].
constexpr double kTitleFont = 9.5;
constexpr double kFigureTitleFont = 11.5;
constexpr double kLabelFont = 8.5;
constexpr double kTickFont = 7.5;
constexpr double kLegendFont = 7.5;
constexpr double kTickLength = 3.5;
constexpr double kMinorTickLength = 2.0;
constexpr double kCellPad = 5.0;

const Color kTextColor{0.1, 0.1, 0.1, 1};
const Color kFrameColor{0.25, 0.25, 0.25, 1};
const Color kGridColor{0.88, 0.88, 0.88, 1};

bool Finite(double v) { return std::isfinite(v); }

void SetColor(cairo_t* cr, const Color& c) { cairo_set_source_rgba(cr, c.r, c.g, c.b, c.a); }

void SetFont(cairo_t* cr, double size, bool bold = false, bool italic = false) {
  cairo_select_font_face(cr, kFontFamily,
                         italic ? CAIRO_FONT_SLANT_OBLIQUE : CAIRO_FONT_SLANT_NORMAL,
                         bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
}

double TextWidth(cairo_t* cr, const std::string& s) {
  if (s.empty()) return 0;
  const std::string clean = SanitizeUtf8(s);
  cairo_text_extents_t e;
  cairo_text_extents(cr, clean.c_str(), &e);
  return e.x_advance;
}

enum class HAlign { kLeft, kCenter, kRight };
enum class VAlign { kTop, kMiddle, kBottom };

// Draws `s` with its box aligned to (x, y). The vertical box is the font's
// ascent/descent, not the glyphs', so neighbouring labels share a baseline.
void DrawText(cairo_t* cr, const std::string& s, double x, double y, HAlign h, VAlign v) {
  if (s.empty()) return;
  const std::string clean = SanitizeUtf8(s);
  cairo_font_extents_t fe;
  cairo_font_extents(cr, &fe);
  cairo_text_extents_t te;
  cairo_text_extents(cr, clean.c_str(), &te);
  double bx = x;
  if (h == HAlign::kCenter) bx -= te.x_advance / 2;
  if (h == HAlign::kRight) bx -= te.x_advance;
  double by = y;
  if (v == VAlign::kTop) by += fe.ascent;
  if (v == VAlign::kMiddle) by += (fe.ascent - fe.descent) / 2;
  if (v == VAlign::kBottom) by -= fe.descent;
  cairo_move_to(cr, bx, by);
  cairo_show_text(cr, clean.c_str());
}

double FontHeight(cairo_t* cr) {
  cairo_font_extents_t fe;
  cairo_font_extents(cr, &fe);
  return fe.ascent + fe.descent;
}

void SetDash(cairo_t* cr, DashPattern dash, double lw) {
  const double s = std::max(1.0, lw);
  switch (dash) {
    case DashPattern::kSolid:
      cairo_set_dash(cr, nullptr, 0, 0);
      break;
    case DashPattern::kDashed: {
      const double d[] = {4.5 * s, 2.5 * s};
      cairo_set_dash(cr, d, 2, 0);
      break;
    }
    case DashPattern::kDotted: {
      const double d[] = {0.01, 2.2 * s};
      cairo_set_dash(cr, d, 2, 0);
      break;
    }
    case DashPattern::kDashDot: {
      const double d[] = {5 * s, 2 * s, 0.01, 2 * s};
      cairo_set_dash(cr, d, 4, 0);
      break;
    }
  }
}

void StrokeStyled(cairo_t* cr, const Style& st) {
  SetColor(cr, st.color);
  cairo_set_line_width(cr, st.line_width_pt);
  SetDash(cr, st.dash, st.line_width_pt);
  cairo_set_line_cap(cr,
                     st.dash == DashPattern::kSolid ? CAIRO_LINE_CAP_BUTT : CAIRO_LINE_CAP_ROUND);
  cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);
  cairo_stroke(cr);
  cairo_set_dash(cr, nullptr, 0, 0);
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_BUTT);
}

void DrawMarker(cairo_t* cr, const Style& st, double x, double y) {
  const double r = st.marker_size_pt / 2;
  cairo_new_path(cr);
  bool stroke_only = false;
  switch (st.marker) {
    case MarkerShape::kNone:
      return;
    case MarkerShape::kCircle:
      cairo_arc(cr, x, y, r, 0, 2 * M_PI);
      break;
    case MarkerShape::kSquare: {
      const double h = r * 0.86;
      cairo_rectangle(cr, x - h, y - h, 2 * h, 2 * h);
      break;
    }
    case MarkerShape::kTriangleUp:
    case MarkerShape::kTriangleDown: {
      const double s = st.marker == MarkerShape::kTriangleUp ? -1 : 1;
      const double rr = r * 1.15;
      cairo_move_to(cr, x, y + s * rr);
      cairo_line_to(cr, x + rr * 0.866, y - s * rr * 0.5);
      cairo_line_to(cr, x - rr * 0.866, y - s * rr * 0.5);
      cairo_close_path(cr);
      break;
    }
    case MarkerShape::kDiamond: {
      const double rr = r * 1.15;
      cairo_move_to(cr, x, y - rr);
      cairo_line_to(cr, x + rr * 0.8, y);
      cairo_line_to(cr, x, y + rr);
      cairo_line_to(cr, x - rr * 0.8, y);
      cairo_close_path(cr);
      break;
    }
    case MarkerShape::kCross: {
      const double h = r * 0.8;
      cairo_move_to(cr, x - h, y - h);
      cairo_line_to(cr, x + h, y + h);
      cairo_move_to(cr, x - h, y + h);
      cairo_line_to(cr, x + h, y - h);
      stroke_only = true;
      break;
    }
    case MarkerShape::kPlus: {
      cairo_move_to(cr, x - r, y);
      cairo_line_to(cr, x + r, y);
      cairo_move_to(cr, x, y - r);
      cairo_line_to(cr, x, y + r);
      stroke_only = true;
      break;
    }
  }
  cairo_set_dash(cr, nullptr, 0, 0);
  if (stroke_only) {
    SetColor(cr, st.color);
    cairo_set_line_width(cr, std::max(1.2, st.line_width_pt));
    cairo_stroke(cr);
    return;
  }
  if (st.filled) {
    SetColor(cr, st.color);
    cairo_fill_preserve(cr);
    cairo_set_source_rgba(cr, 1, 1, 1, 0.9);
    cairo_set_line_width(cr, 0.5);
    cairo_stroke(cr);
  } else {
    cairo_set_source_rgb(cr, 1, 1, 1);
    cairo_fill_preserve(cr);
    SetColor(cr, st.color);
    cairo_set_line_width(cr, 1.1);
    cairo_stroke(cr);
  }
}

// U+2070.. superscript digits and minus, for "10⁻³".
std::string Superscript(int n) {
  static const char* kDigits[] = {"\u2070", "\u00B9", "\u00B2", "\u00B3", "\u2074",
                                  "\u2075", "\u2076", "\u2077", "\u2078", "\u2079"};
  std::string out = n < 0 ? "\u207B" : "";
  const std::string digits = std::to_string(std::abs(n));
  for (char c : digits) out += kDigits[c - '0'];
  return out;
}

std::string UnicodeMinus(std::string s) {
  if (!s.empty() && s[0] == '-') s.replace(0, 1, "\u2212");
  return s;
}

// ---- scales
struct Scale {
  double lo = 0, hi = 1;  // data limits
  bool log = false;
  double p0 = 0, p1 = 1;  // pixel positions of lo and hi
  double Map(double v) const {
    if (log) {
      const double l = std::log10(v), a = std::log10(lo), b = std::log10(hi);
      return p0 + (l - a) / (b - a) * (p1 - p0);
    }
    return p0 + (v - lo) / (hi - lo) * (p1 - p0);
  }
  bool Valid(double v) const { return Finite(v) && (!log || v > 0); }
};

struct Range {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -std::numeric_limits<double>::infinity();
  void Add(double v, bool log) {
    if (!Finite(v) || (log && v <= 0)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  bool Empty() const { return !(lo <= hi); }
};

void Pad(Range* r, bool log) {
  if (r->Empty()) {
    r->lo = log ? 1 : 0;
    r->hi = log ? 10 : 1;
    return;
  }
  if (log) {
    double a = std::log10(r->lo), b = std::log10(r->hi);
    if (b - a < 1e-9) {
      a -= 0.3;
      b += 0.3;
    } else {
      const double m = 0.05 * (b - a);
      a -= m;
      b += m;
    }
    r->lo = std::pow(10, a);
    r->hi = std::pow(10, b);
    return;
  }
  double span = r->hi - r->lo;
  if (span <= 1e-12 * std::max(1.0, std::fabs(r->lo))) {
    const double m = r->lo == 0 ? 1 : std::fabs(r->lo) * 0.05;
    r->lo -= m;
    r->hi += m;
    return;
  }
  r->lo -= 0.05 * span;
  r->hi += 0.05 * span;
}

struct TickSet {
  std::vector<double> values;
  std::vector<std::string> labels;
  std::vector<double> minor;  // unlabelled (log axes)
  std::string multiplier;     // "×10³": tick labels are value / 10³
};

TickSet LinearTicks(double lo, double hi, int max_count) {
  TickSet t;
  double step = 1;
  t.values = NiceTicks(lo, hi, max_count, &step);
  double m = 0;
  for (double v : t.values) m = std::max(m, std::fabs(v));
  double scale = 1;
  if (m >= 1e5 || (m > 0 && m < 1e-3)) {
    const int e3 = static_cast<int>(std::floor(std::log10(m) / 3)) * 3;
    scale = std::pow(10.0, e3);
    t.multiplier = "\u00D710" + Superscript(e3);
  }
  for (double v : t.values) t.labels.push_back(FormatTick(v / scale, step / scale));
  return t;
}

TickSet LogTickSet(double lo, double hi) {
  TickSet t;
  t.values = LogTicks(lo, hi);
  for (double v : t.values) t.labels.push_back(FormatLogTick(v));
  const int a = static_cast<int>(std::floor(std::log10(lo))),
            b = static_cast<int>(std::ceil(std::log10(hi)));
  for (int e = a; e <= b; ++e) {
    for (int k = 2; k <= 9; ++k) {
      const double v = k * std::pow(10.0, e);
      if (v >= lo && v <= hi) t.minor.push_back(v);
    }
  }
  return t;
}

struct LegendEntry {
  int kind;  // Axes::Kind as int
  Style style;
  Color fill;
  std::string label;
};

constexpr double kLegendSample = 20;
constexpr double kLegendGap = 4;
constexpr double kLegendPad = 4;

double LegendRowHeight(cairo_t* cr) { return FontHeight(cr) * 1.25; }

void DrawLegendSample(cairo_t* cr, const LegendEntry& e, double x, double ymid, int kind_band,
                      int kind_span, int kind_errorbars, int kind_markers) {
  if (e.kind == kind_band || e.kind == kind_span) {
    cairo_rectangle(cr, x, ymid - 4, kLegendSample, 8);
    SetColor(cr, e.fill);
    cairo_fill(cr);
    return;
  }
  if (e.kind == kind_errorbars) {
    cairo_new_path(cr);
    cairo_move_to(cr, x + kLegendSample / 2, ymid - 5);
    cairo_line_to(cr, x + kLegendSample / 2, ymid + 5);
    Style bar = e.style;
    bar.dash = DashPattern::kSolid;
    bar.line_width_pt = 0.9;
    StrokeStyled(cr, bar);
    DrawMarker(cr, e.style, x + kLegendSample / 2, ymid);
    return;
  }
  if (e.kind == kind_markers) {
    DrawMarker(cr, e.style, x + kLegendSample / 2, ymid);
    return;
  }
  cairo_new_path(cr);
  cairo_move_to(cr, x, ymid);
  cairo_line_to(cr, x + kLegendSample, ymid);
  StrokeStyled(cr, e.style);
  if (e.style.marker != MarkerShape::kNone) DrawMarker(cr, e.style, x + kLegendSample / 2, ymid);
}

}  // namespace

// ---------------------------------------------------------------- palette
Color HexColor(const char* hex, double alpha) {
  unsigned r = 0, g = 0, b = 0;
  if (hex[0] == '#') ++hex;
  std::sscanf(hex, "%02x%02x%02x", &r, &g, &b);
  return {r / 255.0, g / 255.0, b / 255.0, alpha};
}

Color PaletteColor(int i) {
  // Okabe-Ito, reordered so that consecutive entries alternate dark and light.
  static const char* kHex[] = {"#0072B2", "#D55E00", "#009E73", "#CC79A7",
                               "#E69F00", "#56B4E9", "#000000"};
  constexpr int n = sizeof(kHex) / sizeof(kHex[0]);
  return HexColor(kHex[((i % n) + n) % n]);
}

Style PaletteStyle(int i) {
  static constexpr MarkerShape kMarkers[] = {MarkerShape::kCircle,       MarkerShape::kSquare,
                                             MarkerShape::kTriangleUp,   MarkerShape::kDiamond,
                                             MarkerShape::kTriangleDown, MarkerShape::kCross,
                                             MarkerShape::kPlus};
  static constexpr DashPattern kDashes[] = {DashPattern::kSolid, DashPattern::kDashed,
                                            DashPattern::kDotted, DashPattern::kDashDot};
  Style s;
  s.color = PaletteColor(i);
  s.marker = kMarkers[((i % 7) + 7) % 7];
  s.dash = kDashes[((i % 4) + 4) % 4];
  return s;
}

Color PassColor() { return HexColor("#1B7F3B"); }
Color FailColor() { return HexColor("#C62828"); }
Color NeutralColor() { return HexColor("#333333"); }

// ---------------------------------------------------------------- ticks
std::vector<double> NiceTicks(double lo, double hi, int max_count, double* step_out) {
  std::vector<double> ticks;
  if (!Finite(lo) || !Finite(hi)) return ticks;
  if (hi < lo) std::swap(lo, hi);
  max_count = std::max(2, max_count);
  const double span = hi - lo;
  if (span <= 0) {
    if (step_out) *step_out = 1;
    ticks.push_back(lo);
    return ticks;
  }
  // Smallest 1-2-5 step with at most max_count ticks in [lo, hi].
  double mag = std::pow(10.0, std::floor(std::log10(span / max_count)));
  static constexpr double kMantissa[] = {1, 2, 5, 10, 20, 50};
  double step = mag * 100;
  for (double m : kMantissa) {
    const double s = m * mag;
    const double first = std::ceil(lo / s - 1e-9), last = std::floor(hi / s + 1e-9);
    if (last - first + 1 <= max_count) {
      step = s;
      break;
    }
  }
  const long long first = static_cast<long long>(std::ceil(lo / step - 1e-9));
  const long long last = static_cast<long long>(std::floor(hi / step + 1e-9));
  for (long long k = first; k <= last; ++k) {
    double v = static_cast<double>(k) * step;
    if (std::fabs(v) < step * 1e-9) v = 0;
    ticks.push_back(v);
  }
  if (step_out) *step_out = step;
  return ticks;
}

std::string FormatTick(double v, double step) {
  int decimals = 0;
  if (step > 0 && Finite(step)) {
    decimals = std::max(0, static_cast<int>(-std::floor(std::log10(step) + 1e-9)));
  }
  return UnicodeMinus(FormatFixed(v, std::min(decimals, 12)));
}

std::vector<double> LogTicks(double lo, double hi) {
  std::vector<double> ticks;
  if (!(lo > 0) || !(hi > lo) || !Finite(hi)) return ticks;
  const int a = static_cast<int>(std::ceil(std::log10(lo) - 1e-9));
  const int b = static_cast<int>(std::floor(std::log10(hi) + 1e-9));
  const bool sub = b - a < 1;  // fewer than two decades inside
  for (int e = a - 1; e <= b; ++e) {
    const double d = std::pow(10.0, e);
    const double candidates[] = {d, 2 * d, 5 * d};
    for (int k = 0; k < (sub ? 3 : 1); ++k) {
      const double v = candidates[k];
      if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) ticks.push_back(v);
    }
  }
  // With many decades in little room, label every other decade (handled by the
  // caller's spacing check).
  return ticks;
}

std::string FormatLogTick(double v) {
  if (v >= 1e-3 && v < 1e4) {
    const int decimals = std::max(0, static_cast<int>(-std::floor(std::log10(v) + 1e-9)));
    return FormatFixed(v, decimals);
  }
  const int e = static_cast<int>(std::floor(std::log10(v) + 1e-9));
  const double mant = v / std::pow(10.0, e);
  const std::string p = "10" + Superscript(e);
  if (std::fabs(mant - 1) < 1e-6) return p;
  return FormatFixed(mant, 0) + "\u00D7" + p;
}

// ---------------------------------------------------------------- axes
void Axes::SetXLimits(double lo, double hi) { xlim_ = {lo, hi, true}; }
void Axes::SetYLimits(double lo, double hi) { ylim_ = {lo, hi, true}; }

void Axes::SetXTicks(std::vector<double> values, std::vector<std::string> labels) {
  xtick_values_ = std::move(values);
  xtick_labels_ = std::move(labels);
  xtick_labels_.resize(xtick_values_.size());
}

void Axes::Line(std::vector<double> x, std::vector<double> y, const Style& style,
                std::string label) {
  Item it{Kind::kLine, std::move(x), std::move(y), {}, {}, style, {}, std::move(label)};
  items_.push_back(std::move(it));
}

void Axes::Markers(std::vector<double> x, std::vector<double> y, const Style& style,
                   std::string label, bool autoscale, bool clamp) {
  Item it{Kind::kMarkers, std::move(x), std::move(y), {}, {}, style, {}, std::move(label)};
  it.autoscale = autoscale;
  it.clamp = clamp;
  items_.push_back(std::move(it));
}

void Axes::ErrorBars(std::vector<double> x, std::vector<double> y, std::vector<double> yerr,
                     const Style& style, std::string label) {
  Item it{Kind::kErrorBars, std::move(x), std::move(y), {}, {}, style, {}, std::move(label)};
  it.lo.resize(it.y.size());
  it.hi.resize(it.y.size());
  for (size_t i = 0; i < it.y.size(); ++i) {
    const double e = i < yerr.size() && Finite(yerr[i]) ? std::fabs(yerr[i]) : 0;
    it.lo[i] = it.y[i] - e;
    it.hi[i] = it.y[i] + e;
  }
  items_.push_back(std::move(it));
}

void Axes::Band(std::vector<double> x, std::vector<double> lo, std::vector<double> hi, Color fill,
                std::string label) {
  Item it{Kind::kBand, std::move(x), {}, std::move(lo), std::move(hi), {}, fill, std::move(label)};
  items_.push_back(std::move(it));
}

void Axes::VSpan(double x0, double x1, Color fill, std::string label) {
  Item it{Kind::kVSpan, {x0, x1}, {}, {}, {}, {}, fill, std::move(label)};
  items_.push_back(std::move(it));
}

void Axes::HLine(double y, const Style& style, std::string label, bool autoscale) {
  Item it{Kind::kHLine, {}, {y}, {}, {}, style, {}, std::move(label)};
  it.autoscale = autoscale;
  items_.push_back(std::move(it));
}

void Axes::Annotate(double x, double y, std::string text, bool y_is_fraction, double span_lo,
                    double span_hi, Color color, double dx_pt) {
  annotations_.push_back({x, y, std::move(text), y_is_fraction, span_lo, span_hi, color, dx_pt});
}

// ---------------------------------------------------------------- figure
Figure::Figure(int rows, int cols)
    : rows_(std::max(1, rows)),
      cols_(std::max(1, cols)),
      axes_(static_cast<size_t>(rows_ * cols_)) {}

Axes& Figure::At(int row, int col) { return axes_.at(static_cast<size_t>(row * cols_ + col)); }
const Axes& Figure::At(int row, int col) const {
  return axes_.at(static_cast<size_t>(row * cols_ + col));
}

// The drawing of one axes lives in a local class so that it can reach the
// private items of Axes through Figure's friendship.
class AxesPainter {
 public:
  AxesPainter(cairo_t* cr, const Axes& ax, bool legend_allowed)
      : cr_(cr), ax_(ax), legend_allowed_(legend_allowed) {}

  static std::vector<LegendEntry> Entries(const Axes& ax) {
    std::vector<LegendEntry> out;
    for (const Axes::Item& it : ax.items_) {
      if (it.label.empty()) continue;
      bool dup = false;
      for (const auto& e : out) dup = dup || e.label == it.label;
      if (!dup) out.push_back({static_cast<int>(it.kind), it.style, it.fill, it.label});
    }
    return out;
  }

  static void DrawSample(cairo_t* cr, const LegendEntry& e, double x, double ymid) {
    DrawLegendSample(cr, e, x, ymid, static_cast<int>(Axes::Kind::kBand),
                     static_cast<int>(Axes::Kind::kVSpan), static_cast<int>(Axes::Kind::kErrorBars),
                     static_cast<int>(Axes::Kind::kMarkers));
  }

  void Paint(double x0, double y0, double w, double h) {
    // ---- data limits
    Range xr, yr;
    for (const Axes::Item& it : ax_.items_) {
      if (!it.autoscale) continue;
      for (double v : it.x) xr.Add(v, ax_.xlog_);
      for (double v : it.y) yr.Add(v, ax_.ylog_);
      if (it.kind == Axes::Kind::kBand || it.kind == Axes::Kind::kErrorBars) {
        for (double v : it.lo) yr.Add(v, ax_.ylog_);
        for (double v : it.hi) yr.Add(v, ax_.ylog_);
      }
    }
    for (double v : ax_.xtick_values_) xr.Add(v, ax_.xlog_);
    Pad(&xr, ax_.xlog_);
    Pad(&yr, ax_.ylog_);
    if (!ax_.xtick_values_.empty() && !ax_.xlim_.set) {
      // Categorical axes: half a category of room at both ends.
      const double lo = *std::min_element(ax_.xtick_values_.begin(), ax_.xtick_values_.end());
      const double hi = *std::max_element(ax_.xtick_values_.begin(), ax_.xtick_values_.end());
      xr.lo = std::min(xr.lo, lo - 0.5);
      xr.hi = std::max(xr.hi, hi + 0.5);
    }
    if (ax_.xlim_.set) xr = {ax_.xlim_.lo, ax_.xlim_.hi};
    if (ax_.ylim_.set) yr = {ax_.ylim_.lo, ax_.ylim_.hi};

    // ---- vertical layout
    SetFont(cr_, kTickFont);
    const double tick_h = FontHeight(cr_);
    SetFont(cr_, kLabelFont);
    const double label_h = FontHeight(cr_);
    SetFont(cr_, kTitleFont, true);
    const double title_h = ax_.title_.empty() ? 0 : FontHeight(cr_) + 4;

    const double top = y0 + kCellPad + title_h + tick_h * 0.6;
    const double bottom =
        y0 + h - kCellPad - kTickLength - 2 - tick_h - (ax_.xlabel_.empty() ? 0 : label_h + 3);
    const double plot_h = std::max(10.0, bottom - top);

    // ---- y ticks (their width sets the left margin)
    SetFont(cr_, kTickFont);
    TickSet yt;
    if (ax_.ylog_) {
      yt = LogTickSet(yr.lo, yr.hi);
    } else {
      const int max_count = std::max(2, static_cast<int>(plot_h / (tick_h * 1.9)));
      yt = LinearTicks(yr.lo, yr.hi, std::min(max_count, 9));
    }
    double ytick_w = 0;
    for (const auto& l : yt.labels) ytick_w = std::max(ytick_w, TextWidth(cr_, l));
    const double left =
        x0 + kCellPad + (ax_.ylabel_.empty() ? 0 : label_h + 4) + ytick_w + kTickLength + 3;
    // Room for half of a tick label centred on the right edge.
    const double right = x0 + w - kCellPad - 11;
    const double plot_w = std::max(10.0, right - left);

    ys_ = {yr.lo, yr.hi, ax_.ylog_, bottom, top};
    xs_ = {xr.lo, xr.hi, ax_.xlog_, left, left + plot_w};

    // ---- x ticks
    TickSet xt;
    if (!ax_.xtick_values_.empty()) {
      xt.values = ax_.xtick_values_;
      xt.labels = ax_.xtick_labels_;
    } else if (ax_.xlog_) {
      xt = LogTickSet(xr.lo, xr.hi);
    } else {
      int max_count = std::max(2, static_cast<int>(plot_w / 18));
      for (;;) {
        xt = LinearTicks(xr.lo, xr.hi, std::min(max_count, 12));
        double widest = 0;
        for (const auto& l : xt.labels) widest = std::max(widest, TextWidth(cr_, l));
        if (max_count <= 2 || static_cast<double>(xt.values.size()) * (widest + 6.5) <= plot_w)
          break;
        --max_count;
      }
      // Too few ticks for a readable grid: twice as many, with every other
      // one labelled (the label stride below).
      if (xt.values.size() <= 3) {
        for (int dense = std::min(12, static_cast<int>(plot_w / 9));
             dense > static_cast<int>(xt.values.size()); --dense) {
          TickSet d = LinearTicks(xr.lo, xr.hi, dense);
          double widest = 0;
          for (const auto& l : d.labels) widest = std::max(widest, TextWidth(cr_, l));
          if (d.values.size() > xt.values.size() &&
              static_cast<double>(d.values.size()) * (widest + 6.5) <= 2 * plot_w) {
            xt = d;
            break;
          }
        }
      }
    }

    // ---- background, grid, frame
    cairo_save(cr_);
    cairo_rectangle(cr_, left, top, plot_w, plot_h);
    cairo_set_source_rgb(cr_, 1, 1, 1);
    cairo_fill(cr_);
    cairo_set_line_width(cr_, 0.5);
    SetColor(cr_, kGridColor);
    for (double v : yt.values) {
      if (!ys_.Valid(v) || v < std::min(yr.lo, yr.hi) || v > std::max(yr.lo, yr.hi)) continue;
      const double py = ys_.Map(v);
      cairo_move_to(cr_, left, py);
      cairo_line_to(cr_, left + plot_w, py);
    }
    for (double v : xt.values) {
      if (!xs_.Valid(v) || v < xr.lo || v > xr.hi) continue;
      const double px = xs_.Map(v);
      cairo_move_to(cr_, px, top);
      cairo_line_to(cr_, px, top + plot_h);
    }
    cairo_stroke(cr_);

    // ---- items, clipped to the plot area
    cairo_save(cr_);
    cairo_rectangle(cr_, left, top, plot_w, plot_h);
    cairo_clip(cr_);
    std::vector<const Axes::Item*> order;
    for (const Axes::Item& it : ax_.items_) order.push_back(&it);
    std::stable_sort(order.begin(), order.end(), [](const Axes::Item* a, const Axes::Item* b) {
      return static_cast<int>(a->kind) < static_cast<int>(b->kind);
    });
    for (const Axes::Item* it : order) PaintItem(*it);
    cairo_restore(cr_);

    if (!ax_.note_.empty()) {
      SetFont(cr_, kLabelFont, false, true);
      cairo_set_source_rgb(cr_, 0.45, 0.45, 0.45);
      DrawText(cr_, ax_.note_, left + plot_w / 2, top + plot_h / 2, HAlign::kCenter,
               VAlign::kMiddle);
    }

    cairo_rectangle(cr_, left, top, plot_w, plot_h);
    SetColor(cr_, kFrameColor);
    cairo_set_line_width(cr_, 0.8);
    cairo_stroke(cr_);

    // ---- ticks and labels
    SetFont(cr_, kTickFont);
    SetColor(cr_, kTextColor);
    cairo_set_line_width(cr_, 0.8);
    // y
    double last_label_y = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < yt.values.size(); ++i) {
      const double v = yt.values[i];
      if (!ys_.Valid(v)) continue;
      const double py = ys_.Map(v);
      if (py < top - 0.5 || py > bottom + 0.5) continue;
      SetColor(cr_, kFrameColor);
      cairo_move_to(cr_, left, py);
      cairo_line_to(cr_, left - kTickLength, py);
      cairo_stroke(cr_);
      if (last_label_y - py < tick_h * 1.1) continue;  // would overlap the previous label
      SetColor(cr_, kTextColor);
      DrawText(cr_, yt.labels[i], left - kTickLength - 2, py, HAlign::kRight, VAlign::kMiddle);
      last_label_y = py;
    }
    for (double v : yt.minor) {
      const double py = ys_.Map(v);
      if (py < top || py > bottom) continue;
      SetColor(cr_, kFrameColor);
      cairo_move_to(cr_, left, py);
      cairo_line_to(cr_, left - kMinorTickLength, py);
      cairo_stroke(cr_);
    }
    // x: thin out labels so that neighbours keep a gap.
    double widest = 0, min_gap = std::numeric_limits<double>::infinity();
    for (const auto& l : xt.labels) widest = std::max(widest, TextWidth(cr_, l));
    for (size_t i = 1; i < xt.values.size(); ++i) {
      if (xs_.Valid(xt.values[i]) && xs_.Valid(xt.values[i - 1])) {
        min_gap = std::min(min_gap, std::fabs(xs_.Map(xt.values[i]) - xs_.Map(xt.values[i - 1])));
      }
    }
    size_t stride = 1;
    while (min_gap * static_cast<double>(stride) < widest + 6 && stride < xt.values.size())
      ++stride;
    for (size_t i = 0; i < xt.values.size(); ++i) {
      const double v = xt.values[i];
      if (!xs_.Valid(v)) continue;
      const double px = xs_.Map(v);
      if (px < left - 0.5 || px > left + plot_w + 0.5) continue;
      SetColor(cr_, kFrameColor);
      cairo_move_to(cr_, px, bottom);
      cairo_line_to(cr_, px, bottom + kTickLength);
      cairo_stroke(cr_);
      if (i % stride != 0) continue;
      SetColor(cr_, kTextColor);
      DrawText(cr_, xt.labels[i], px, bottom + kTickLength + 1.5, HAlign::kCenter, VAlign::kTop);
    }
    for (double v : xt.minor) {
      const double px = xs_.Map(v);
      if (px < left || px > left + plot_w) continue;
      SetColor(cr_, kFrameColor);
      cairo_move_to(cr_, px, bottom);
      cairo_line_to(cr_, px, bottom + kMinorTickLength);
      cairo_stroke(cr_);
    }
    SetColor(cr_, kTextColor);
    if (!yt.multiplier.empty()) {
      DrawText(cr_, yt.multiplier, left, top - 1.5, HAlign::kLeft, VAlign::kBottom);
    }
    if (!xt.multiplier.empty()) {
      DrawText(cr_, xt.multiplier, left + plot_w, bottom + kTickLength + tick_h + 2, HAlign::kRight,
               VAlign::kTop);
    }

    // ---- axis labels and title
    SetFont(cr_, kLabelFont);
    if (!ax_.xlabel_.empty()) {
      DrawText(cr_, ax_.xlabel_, left + plot_w / 2, y0 + h - kCellPad, HAlign::kCenter,
               VAlign::kBottom);
    }
    if (!ax_.ylabel_.empty()) {
      cairo_save(cr_);
      cairo_translate(cr_, x0 + kCellPad, top + plot_h / 2);
      cairo_rotate(cr_, -M_PI / 2);
      DrawText(cr_, ax_.ylabel_, 0, 0, HAlign::kCenter, VAlign::kTop);
      cairo_restore(cr_);
    }
    if (!ax_.title_.empty()) {
      SetFont(cr_, kTitleFont, true);
      DrawText(cr_, ax_.title_, left + plot_w / 2, y0 + kCellPad, HAlign::kCenter, VAlign::kTop);
    }

    // ---- annotations
    for (const auto& a : ax_.annotations_) {
      SetFont(cr_, kTickFont);
      if (!xs_.Valid(a.x)) continue;
      const double px = xs_.Map(a.x);
      if (px < left || px > left + plot_w) continue;
      if (a.span_lo < a.span_hi && xs_.Valid(a.span_lo) && xs_.Valid(a.span_hi)) {
        const double avail = std::fabs(xs_.Map(a.span_hi) - xs_.Map(a.span_lo));
        if (TextWidth(cr_, a.text) + 2 > avail) continue;
      }
      double py;
      if (a.y_is_fraction) {
        py = bottom - a.y * plot_h;
      } else {
        if (!ys_.Valid(a.y)) continue;
        py = ys_.Map(a.y);
      }
      SetColor(cr_, a.color);
      if (a.dx_pt > 0) {
        DrawText(cr_, a.text, px + a.dx_pt, py, HAlign::kLeft, VAlign::kMiddle);
      } else {
        DrawText(cr_, a.text, px, py, HAlign::kCenter, VAlign::kMiddle);
      }
    }

    // ---- legend
    if (legend_allowed_ && ax_.legend_ != LegendLocation::kNone)
      PaintLegend(left, top, plot_w, plot_h);
    cairo_restore(cr_);
  }

 private:
  void PaintItem(const Axes::Item& it) {
    switch (it.kind) {
      case Axes::Kind::kVSpan: {
        if (it.x.size() < 2 || !xs_.Valid(it.x[0]) || !xs_.Valid(it.x[1])) return;
        const double a = xs_.Map(it.x[0]), b = xs_.Map(it.x[1]);
        cairo_rectangle(cr_, std::min(a, b), ys_.p1, std::fabs(b - a), ys_.p0 - ys_.p1);
        SetColor(cr_, it.fill);
        cairo_fill(cr_);
        return;
      }
      case Axes::Kind::kBand: {
        // Each run of finite samples is one polygon.
        size_t i = 0;
        const size_t n = std::min({it.x.size(), it.lo.size(), it.hi.size()});
        while (i < n) {
          while (i < n && !(xs_.Valid(it.x[i]) && ys_.Valid(it.lo[i]) && ys_.Valid(it.hi[i]))) ++i;
          size_t j = i;
          while (j < n && xs_.Valid(it.x[j]) && ys_.Valid(it.lo[j]) && ys_.Valid(it.hi[j])) ++j;
          if (j - i >= 2) {
            cairo_new_path(cr_);
            for (size_t k = i; k < j; ++k) cairo_line_to(cr_, xs_.Map(it.x[k]), ys_.Map(it.hi[k]));
            for (size_t k = j; k-- > i;) cairo_line_to(cr_, xs_.Map(it.x[k]), ys_.Map(it.lo[k]));
            cairo_close_path(cr_);
            SetColor(cr_, it.fill);
            cairo_fill(cr_);
          }
          i = j;
        }
        return;
      }
      case Axes::Kind::kHLine: {
        if (it.y.empty() || !ys_.Valid(it.y[0])) return;
        const double py = ys_.Map(it.y[0]);
        cairo_new_path(cr_);
        cairo_move_to(cr_, xs_.p0, py);
        cairo_line_to(cr_, xs_.p1, py);
        StrokeStyled(cr_, it.style);
        return;
      }
      case Axes::Kind::kLine: {
        cairo_new_path(cr_);
        bool pen = false;
        const size_t n = std::min(it.x.size(), it.y.size());
        for (size_t i = 0; i < n; ++i) {
          if (!xs_.Valid(it.x[i]) || !ys_.Valid(it.y[i])) {
            pen = false;
            continue;
          }
          const double px = xs_.Map(it.x[i]), py = ys_.Map(it.y[i]);
          if (pen) {
            cairo_line_to(cr_, px, py);
          } else {
            cairo_move_to(cr_, px, py);
          }
          pen = true;
        }
        StrokeStyled(cr_, it.style);
        if (it.style.marker != MarkerShape::kNone) {
          for (size_t i = 0; i < n; ++i) {
            if (xs_.Valid(it.x[i]) && ys_.Valid(it.y[i])) {
              DrawMarker(cr_, it.style, xs_.Map(it.x[i]), ys_.Map(it.y[i]));
            }
          }
        }
        return;
      }
      case Axes::Kind::kErrorBars: {
        const size_t n = std::min(it.x.size(), it.y.size());
        Style bar = it.style;
        bar.dash = DashPattern::kSolid;
        bar.line_width_pt = 0.9;
        const double cap = it.style.marker_size_pt * 0.45;
        for (size_t i = 0; i < n; ++i) {
          if (!xs_.Valid(it.x[i])) continue;
          const double px = xs_.Map(it.x[i]);
          double lo = it.lo[i], hi = it.hi[i];
          if (ys_.log && lo <= 0) lo = ys_.lo;
          if (!ys_.Valid(lo) || !ys_.Valid(hi) || hi == lo) continue;
          const double pl = ys_.Map(lo), ph = ys_.Map(hi);
          cairo_new_path(cr_);
          cairo_move_to(cr_, px, pl);
          cairo_line_to(cr_, px, ph);
          cairo_move_to(cr_, px - cap, pl);
          cairo_line_to(cr_, px + cap, pl);
          cairo_move_to(cr_, px - cap, ph);
          cairo_line_to(cr_, px + cap, ph);
          StrokeStyled(cr_, bar);
        }
        for (size_t i = 0; i < n; ++i) {
          if (xs_.Valid(it.x[i]) && ys_.Valid(it.y[i])) {
            DrawMarker(cr_, it.style, xs_.Map(it.x[i]), ys_.Map(it.y[i]));
          }
        }
        return;
      }
      case Axes::Kind::kMarkers: {
        const size_t n = std::min(it.x.size(), it.y.size());
        const double r = it.style.marker_size_pt / 2 + 1;
        for (size_t i = 0; i < n; ++i) {
          if (!Finite(it.x[i]) || !Finite(it.y[i])) continue;
          double px, py;
          if (it.clamp) {
            px = xs_.Valid(it.x[i]) ? xs_.Map(it.x[i]) : xs_.p0;
            py = ys_.Valid(it.y[i]) ? ys_.Map(it.y[i]) : ys_.p0;
            px = std::clamp(px, std::min(xs_.p0, xs_.p1) + r, std::max(xs_.p0, xs_.p1) - r);
            py = std::clamp(py, std::min(ys_.p0, ys_.p1) + r, std::max(ys_.p0, ys_.p1) - r);
          } else {
            if (!xs_.Valid(it.x[i]) || !ys_.Valid(it.y[i])) continue;
            px = xs_.Map(it.x[i]);
            py = ys_.Map(it.y[i]);
          }
          DrawMarker(cr_, it.style, px, py);
        }
        return;
      }
    }
  }

  void PaintLegend(double left, double top, double plot_w, double plot_h) {
    const std::vector<LegendEntry> entries = Entries(ax_);
    if (entries.empty()) return;
    SetFont(cr_, kLegendFont);
    const double row = LegendRowHeight(cr_);
    double text_w = 0;
    for (const auto& e : entries) text_w = std::max(text_w, TextWidth(cr_, e.label));
    const double bw = kLegendPad * 2 + kLegendSample + kLegendGap + text_w;
    const double bh = kLegendPad * 2 + row * static_cast<double>(entries.size());
    const double m = 4;
    struct Corner {
      LegendLocation loc;
      double x, y;
    };
    const Corner corners[] = {
        {LegendLocation::kUpperRight, left + plot_w - m - bw, top + m},
        {LegendLocation::kUpperLeft, left + m, top + m},
        {LegendLocation::kLowerLeft, left + m, top + plot_h - m - bh},
        {LegendLocation::kLowerRight, left + plot_w - m - bw, top + plot_h - m - bh},
    };
    Corner chosen = corners[0];
    if (ax_.legend_ == LegendLocation::kBest) {
      long best = -1;
      for (const Corner& c : corners) {
        const long n = CountInside(c.x - 3, c.y - 3, bw + 6, bh + 6);
        if (best < 0 || n < best) {
          best = n;
          chosen = c;
        }
      }
    } else {
      for (const Corner& c : corners) {
        if (c.loc == ax_.legend_) chosen = c;
      }
    }
    cairo_rectangle(cr_, chosen.x, chosen.y, bw, bh);
    cairo_set_source_rgba(cr_, 1, 1, 1, 0.88);
    cairo_fill_preserve(cr_);
    cairo_set_source_rgb(cr_, 0.7, 0.7, 0.7);
    cairo_set_line_width(cr_, 0.6);
    cairo_stroke(cr_);
    double y = chosen.y + kLegendPad + row / 2;
    for (const auto& e : entries) {
      DrawSample(cr_, e, chosen.x + kLegendPad, y);
      SetFont(cr_, kLegendFont);
      SetColor(cr_, kTextColor);
      DrawText(cr_, e.label, chosen.x + kLegendPad + kLegendSample + kLegendGap, y, HAlign::kLeft,
               VAlign::kMiddle);
      y += row;
    }
  }

  // Data points (and line vertices, band edges) inside a pixel rectangle.
  long CountInside(double x, double y, double w, double h) const {
    long n = 0;
    auto count = [&](double vx, double vy) {
      if (!xs_.Valid(vx) || !ys_.Valid(vy)) return;
      const double px = xs_.Map(vx), py = ys_.Map(vy);
      if (px >= x && px <= x + w && py >= y && py <= y + h) ++n;
    };
    for (const Axes::Item& it : ax_.items_) {
      if (it.kind == Axes::Kind::kVSpan || it.kind == Axes::Kind::kHLine) continue;
      // Lines with many vertices are subsampled: the legend only has to avoid
      // their shape.
      const size_t npts = it.x.size();
      const size_t stride = std::max<size_t>(1, npts / 400);
      for (size_t i = 0; i < npts; i += stride) {
        if (it.kind == Axes::Kind::kBand) {
          count(it.x[i], it.lo[i]);
          count(it.x[i], it.hi[i]);
          count(it.x[i], 0.5 * (it.lo[i] + it.hi[i]));
        } else if (i < it.y.size()) {
          count(it.x[i], it.y[i]);
          if (it.kind == Axes::Kind::kErrorBars) {
            count(it.x[i], it.lo[i]);
            count(it.x[i], it.hi[i]);
          }
        }
      }
    }
    return n;
  }

  cairo_t* cr_;
  const Axes& ax_;
  bool legend_allowed_;
  Scale xs_, ys_;
};

void Figure::Draw(cairo_t* cr, double x, double y, double width_pt, double height_pt) const {
  cairo_save(cr);
  cairo_font_options_t* fo = cairo_font_options_create();
  // No hinting: identical layout on raster and PDF surfaces and across font
  // rasteriser versions.
  cairo_font_options_set_hint_style(fo, CAIRO_HINT_STYLE_NONE);
  cairo_font_options_set_hint_metrics(fo, CAIRO_HINT_METRICS_OFF);
  cairo_font_options_set_antialias(fo, CAIRO_ANTIALIAS_GRAY);
  cairo_set_font_options(cr, fo);
  cairo_font_options_destroy(fo);
  cairo_set_antialias(cr, CAIRO_ANTIALIAS_DEFAULT);

  double top = y;
  if (!title_.empty()) {
    SetFont(cr, kFigureTitleFont, true);
    SetColor(cr, kTextColor);
    DrawText(cr, title_, x + width_pt / 2, y + 4, HAlign::kCenter, VAlign::kTop);
    top += FontHeight(cr) + 6;
  }

  // Shared legend: entries of all axes, laid out in rows.
  std::vector<LegendEntry> shared;
  if (shared_legend_) {
    for (const Axes& ax : axes_) {
      for (const auto& e : AxesPainter::Entries(ax)) {
        bool dup = false;
        for (const auto& s : shared) dup = dup || s.label == e.label;
        if (!dup) shared.push_back(e);
      }
    }
  }
  double legend_h = 0;
  std::vector<std::vector<size_t>> legend_rows;
  std::vector<double> row_widths;
  if (!shared.empty()) {
    SetFont(cr, kLegendFont);
    const double avail = width_pt - 20;
    std::vector<size_t> cur;
    double cur_w = 0;
    for (size_t i = 0; i < shared.size(); ++i) {
      const double ew = kLegendSample + kLegendGap + TextWidth(cr, shared[i].label) + 14;
      if (!cur.empty() && cur_w + ew > avail) {
        legend_rows.push_back(cur);
        row_widths.push_back(cur_w);
        cur.clear();
        cur_w = 0;
      }
      cur.push_back(i);
      cur_w += ew;
    }
    legend_rows.push_back(cur);
    row_widths.push_back(cur_w);
    legend_h = LegendRowHeight(cr) * static_cast<double>(legend_rows.size()) + 8;
  }

  const double grid_h = height_pt - (top - y) - legend_h;
  const double cw = width_pt / cols_, ch = grid_h / rows_;
  for (int r = 0; r < rows_; ++r) {
    for (int c = 0; c < cols_; ++c) {
      AxesPainter painter(cr, At(r, c), !shared_legend_);
      painter.Paint(x + c * cw, top + r * ch, cw, ch);
    }
  }

  if (!shared.empty()) {
    SetFont(cr, kLegendFont);
    const double row = LegendRowHeight(cr);
    double ly = top + grid_h + 4 + row / 2;
    for (size_t r = 0; r < legend_rows.size(); ++r) {
      double lx = x + (width_pt - row_widths[r]) / 2;
      for (size_t i : legend_rows[r]) {
        AxesPainter::DrawSample(cr, shared[i], lx, ly);
        SetFont(cr, kLegendFont);
        SetColor(cr, kTextColor);
        DrawText(cr, shared[i].label, lx + kLegendSample + kLegendGap, ly, HAlign::kLeft,
                 VAlign::kMiddle);
        lx += kLegendSample + kLegendGap + TextWidth(cr, shared[i].label) + 14;
      }
      ly += row;
    }
  }
  cairo_restore(cr);
}

// ---------------------------------------------------------------- raster
RgbaImage Rasterize(const Figure& figure, double width_pt, double height_pt, double dpi) {
  RgbaImage img;
  img.width = std::max(1, static_cast<int>(std::lround(width_pt / 72.0 * dpi)));
  img.height = std::max(1, static_cast<int>(std::lround(height_pt / 72.0 * dpi)));
  cairo_surface_t* surface = cairo_image_surface_create(CAIRO_FORMAT_ARGB32, img.width, img.height);
  cairo_t* cr = cairo_create(surface);
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  cairo_scale(cr, img.width / width_pt, img.height / height_pt);
  figure.Draw(cr, 0, 0, width_pt, height_pt);
  const cairo_status_t status = cairo_status(cr);
  cairo_destroy(cr);
  cairo_surface_flush(surface);
  if (status != CAIRO_STATUS_SUCCESS) {
    cairo_surface_destroy(surface);
    throw Error(ErrorKind::kInternal,
                std::string("cairo drawing failed: ") + cairo_status_to_string(status));
  }
  const unsigned char* data = cairo_image_surface_get_data(surface);
  const int stride = cairo_image_surface_get_stride(surface);
  img.pixels.resize(static_cast<size_t>(img.width) * img.height * 4);
  for (int yy = 0; yy < img.height; ++yy) {
    const auto* row =
        reinterpret_cast<const std::uint32_t*>(data + static_cast<size_t>(yy) * stride);
    std::uint8_t* out = img.pixels.data() + static_cast<size_t>(yy) * img.width * 4;
    for (int xx = 0; xx < img.width; ++xx) {
      // ARGB32: native-endian 32-bit words, premultiplied alpha.
      const std::uint32_t p = row[xx];
      const unsigned a = p >> 24, r = (p >> 16) & 255, g = (p >> 8) & 255, b = p & 255;
      auto un = [a](unsigned c) -> std::uint8_t {
        return a == 0 ? 0 : static_cast<std::uint8_t>(std::min(255u, (c * 255 + a / 2) / a));
      };
      out[4 * xx + 0] = un(r);
      out[4 * xx + 1] = un(g);
      out[4 * xx + 2] = un(b);
      out[4 * xx + 3] = static_cast<std::uint8_t>(a);
    }
  }
  cairo_surface_destroy(surface);
  return img;
}

void WritePng(const RgbaImage& image, double dpi, const std::string& path) {
  WriteFileAtomic(path, EncodePng(image, dpi));
}

}  // namespace chambercal::report
