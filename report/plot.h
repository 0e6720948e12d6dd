// A small plotting layer over cairo: figures made of a grid of axes, each axes
// holding lines, markers, error bars, shaded bands and spans, with 1-2-5 ticks,
// labelled axes, a legend and titles.
//
// All geometry is in points (1/72 in). Figure::Draw() paints onto any cairo
// context (an image surface for PNGs, a PDF surface for vector plots in the
// datasheet), so both outputs come from the same drawing code. Rasterize()
// renders into an in-memory RGBA buffer and EncodePng()/WritePng() write it
// with OpenImageIO.
//
// This header does not include cairo: cairo_t is declared exactly as cairo.h
// declares it, so callers that only build figures need no cairo headers.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

typedef struct _cairo cairo_t;  // NOLINT: cairo's own declaration of its context type.

namespace chambercal::report {

class AxesPainter;

struct Color {
  double r = 0, g = 0, b = 0, a = 1;  // each in [0, 1]
};

// Parses "#rrggbb"; used for the palette constants.
Color HexColor(const char* hex, double alpha = 1);

enum class MarkerShape {
  kNone,
  kCircle,
  kSquare,
  kTriangleUp,
  kDiamond,
  kTriangleDown,
  kCross,  // x
  kPlus,   // +
};

enum class DashPattern { kSolid, kDashed, kDotted, kDashDot };

struct Style {
  Color color;
  MarkerShape marker = MarkerShape::kCircle;
  DashPattern dash = DashPattern::kSolid;
  // Hollow markers are drawn with a white fill and a coloured outline.
  bool filled = true;
  double line_width_pt = 1.3;
  double marker_size_pt = 5.0;  // outer diameter of a marker
};

// The palette: Okabe-Ito colours (distinguishable with colour-vision
// deficiencies) ordered so that neighbours also differ in grey level, each
// entry with its own marker shape and dash pattern so that series stay
// distinguishable in grey print. Index i cycles.
Style PaletteStyle(int i);
Color PaletteColor(int i);

// Colours with a meaning, shared by plots, HTML and PDF.
Color PassColor();     // green
Color FailColor();     // red
Color NeutralColor();  // dark grey (model curves, references)

// ---------------------------------------------------------------- ticks
// Nice linear ticks: the densest step of the form {1, 2, 5} x 10^n that puts
// at most `max_count` ticks in [lo, hi]. `step` (if non-null) receives it.
std::vector<double> NiceTicks(double lo, double hi, int max_count, double* step = nullptr);
// Tick label for `v` on a grid of spacing `step`: just enough decimals to
// tell neighbours apart, a real minus sign, and "0" for -0.
std::string FormatTick(double v, double step);
// Decade ticks (10^n) in [lo, hi] (lo > 0); when fewer than two decades fit,
// 2 and 5 times each decade are included so that the axis still has labels.
std::vector<double> LogTicks(double lo, double hi);
// Label of a log tick: plain decimal for 1e-3 <= v < 1e4, else "10⁻⁵" style.
std::string FormatLogTick(double v);

// ---------------------------------------------------------------- axes
enum class LegendLocation {
  kNone,
  kBest,  // the corner that covers the fewest data points
  kUpperRight,
  kUpperLeft,
  kLowerLeft,
  kLowerRight,
};

class Axes {
 public:
  void SetTitle(std::string title) { title_ = std::move(title); }
  void SetXLabel(std::string label) { xlabel_ = std::move(label); }
  void SetYLabel(std::string label) { ylabel_ = std::move(label); }
  // Fixed limits; otherwise the range of the data plus a 5 % margin.
  void SetXLimits(double lo, double hi);
  void SetYLimits(double lo, double hi);
  // Logarithmic scale; non-positive values are not drawn on a log axis.
  void SetXLog(bool log) { xlog_ = log; }
  void SetYLog(bool log) { ylog_ = log; }
  // Explicit x ticks with labels (categorical axes); replaces automatic ticks.
  void SetXTicks(std::vector<double> values, std::vector<std::string> labels);
  void SetLegend(LegendLocation where) { legend_ = where; }
  // Text drawn in the middle of an axes that has nothing to show.
  void SetNote(std::string note) { note_ = std::move(note); }

  // Series. x and y have equal lengths; a non-finite value breaks a line
  // (so one series can hold many separate segments). An empty label keeps the
  // series out of the legend. With `autoscale` false the series does not widen
  // the automatic limits; with `clamp` true its markers outside the view are
  // drawn on the nearest edge (flagging out-of-range points, e.g. a fit that
  // did not converge) instead of being clipped away.
  void Line(std::vector<double> x, std::vector<double> y, const Style& style,
            std::string label = "");
  void Markers(std::vector<double> x, std::vector<double> y, const Style& style,
               std::string label = "", bool autoscale = true, bool clamp = false);
  // Markers with symmetric vertical error bars of half-length yerr.
  void ErrorBars(std::vector<double> x, std::vector<double> y, std::vector<double> yerr,
                 const Style& style, std::string label = "");
  // Shaded band between lo(x) and hi(x).
  void Band(std::vector<double> x, std::vector<double> lo, std::vector<double> hi, Color fill,
            std::string label = "");
  // Shaded vertical span x0..x1 over the full height.
  void VSpan(double x0, double x1, Color fill, std::string label = "");
  // Horizontal reference line over the full width (limits, zero lines).
  void HLine(double y, const Style& style, std::string label = "", bool autoscale = true);
  // Text at data x; y is data y, or a fraction of the axes height (0 bottom,
  // 1 top) when `y_is_fraction`. When span_lo < span_hi the text is drawn only
  // if it fits between those data x values (labels of narrow spans vanish
  // instead of overlapping). With dx_pt > 0 the text starts dx_pt points right
  // of x (labels beside a marker) instead of being centred on it.
  void Annotate(double x, double y, std::string text, bool y_is_fraction = false,
                double span_lo = 0, double span_hi = 0, Color color = {0.2, 0.2, 0.2, 1},
                double dx_pt = 0);

  bool HasData() const { return !items_.empty(); }

 private:
  friend class Figure;
  friend class AxesPainter;
  enum class Kind { kVSpan, kBand, kHLine, kLine, kErrorBars, kMarkers };
  struct Item {
    Kind kind;
    std::vector<double> x, y, lo, hi;  // lo/hi: band edges, or y -/+ error
    Style style;
    Color fill;
    std::string label;
    bool autoscale = true;
    bool clamp = false;
  };
  struct Annotation {
    double x, y;
    std::string text;
    bool y_is_fraction;
    double span_lo, span_hi;
    Color color;
    double dx_pt;
  };
  struct Limits {
    double lo = 0, hi = 0;
    bool set = false;
  };

  std::string title_, xlabel_, ylabel_, note_;
  Limits xlim_, ylim_;
  bool xlog_ = false, ylog_ = false;
  std::vector<double> xtick_values_;
  std::vector<std::string> xtick_labels_;
  LegendLocation legend_ = LegendLocation::kBest;
  std::vector<Item> items_;
  std::vector<Annotation> annotations_;
};

// ---------------------------------------------------------------- figure
class Figure {
 public:
  Figure(int rows, int cols);
  Axes& At(int row, int col);
  const Axes& At(int row, int col) const;
  int rows() const { return rows_; }
  int cols() const { return cols_; }
  void SetTitle(std::string title) { title_ = std::move(title); }
  // One legend for the whole figure, in rows below the axes; the entries are
  // the distinct labels of all axes (the axes' own legends are then off).
  void SetSharedLegend(bool shared) { shared_legend_ = shared; }

  // Paints the figure into the rectangle (x, y, width, height) of `cr`'s user
  // space, in points. Restores the context's state before returning.
  void Draw(cairo_t* cr, double x, double y, double width_pt, double height_pt) const;

 private:
  int rows_, cols_;
  std::vector<Axes> axes_;
  std::string title_;
  bool shared_legend_ = false;
};

// ---------------------------------------------------------------- raster
struct RgbaImage {
  int width = 0, height = 0;
  std::vector<std::uint8_t>
      pixels;  // row-major, 4 bytes per pixel, straight (not premultiplied) alpha
};

// Renders `figure` at `dpi` pixels per inch on an opaque white background:
// the image is round(width_pt / 72 * dpi) x round(height_pt / 72 * dpi).
RgbaImage Rasterize(const Figure& figure, double width_pt, double height_pt, double dpi);
// PNG bytes of `image`, written by OpenImageIO (report/png_writer.cc); the
// resolution is stored as `dpi`. Throws chambercal::Error (kIo) if encoding
// fails.
std::string EncodePng(const RgbaImage& image, double dpi);
// EncodePng() written atomically to `path`.
void WritePng(const RgbaImage& image, double dpi, const std::string& path);

// Font used by every text of the report (plots, PDF pages).
inline constexpr const char* kFontFamily = "DejaVu Sans";

}  // namespace chambercal::report
