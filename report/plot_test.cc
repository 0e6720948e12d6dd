// Ticks, rasterisation and golden images of the plots.
//
// Golden images live in report/testdata/. After an intended change of the
// plots, regenerate them with
//   CHAMBERCAL_UPDATE_GOLDENS=1 ./report_image_test --gtest_filter='Golden*'
// (or `CHAMBERCAL_UPDATE_GOLDENS=1 ctest -R Golden`), look at every image and
// commit them. A failing comparison writes the rendered image and a diff
// next to the test binary (test_out/).
#include <gtest/gtest.h>

#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "core/atomic_file.h"
#include "report/figures.h"
#include "report/plot.h"
#include "report/testing/synthetic.h"

namespace chambercal::report {
namespace {

TEST(NiceTicks, UsesOneTwoFiveSteps) {
  double step = 0;
  EXPECT_EQ(NiceTicks(0, 10, 6, &step), (std::vector<double>{0, 2, 4, 6, 8, 10}));
  EXPECT_DOUBLE_EQ(step, 2);
  EXPECT_EQ(NiceTicks(-40, 85, 7, &step), (std::vector<double>{-40, -20, 0, 20, 40, 60, 80}));
  EXPECT_DOUBLE_EQ(step, 20);
  NiceTicks(0, 1, 3, &step);
  EXPECT_DOUBLE_EQ(step, 0.5);
  // Every step is 1, 2 or 5 times a power of ten, and the count respects the limit.
  for (double span : {0.0037, 0.51, 7.0, 123.0, 98765.0}) {
    for (int n = 2; n <= 10; ++n) {
      const auto t = NiceTicks(-span / 3, span, n, &step);
      ASSERT_LE(static_cast<int>(t.size()), n) << span << " " << n;
      ASSERT_GE(t.size(), 1u);
      const double mant = step / std::pow(10.0, std::floor(std::log10(step) + 1e-12));
      EXPECT_TRUE(std::fabs(mant - 1) < 1e-9 || std::fabs(mant - 2) < 1e-9 ||
                  std::fabs(mant - 5) < 1e-9)
          << step;
    }
  }
}

TEST(NiceTicks, LabelsHaveJustEnoughDecimals) {
  EXPECT_EQ(FormatTick(0.2, 0.2), "0.2");
  EXPECT_EQ(FormatTick(-0.05, 0.05), "\u22120.05");  // real minus sign
  EXPECT_EQ(FormatTick(-0.0, 0.5), "0.0");
  EXPECT_EQ(FormatTick(1500, 500), "1500");
}

TEST(LogTicks, DecadesAndSubdecades) {
  EXPECT_EQ(LogTicks(0.01, 1000), (std::vector<double>{0.01, 0.1, 1, 10, 100, 1000}));
  // Less than two decades: 2 and 5 are added so that the axis keeps labels.
  const auto t = LogTicks(3, 40);
  EXPECT_EQ(t, (std::vector<double>{5, 10, 20}));
  EXPECT_EQ(FormatLogTick(0.01), "0.01");
  EXPECT_EQ(FormatLogTick(1000), "1000");
  EXPECT_EQ(FormatLogTick(1e-5), "10\u207B\u2075");
  EXPECT_EQ(FormatLogTick(2e6), "2\u00D710\u2076");
}

TEST(Rasterize, SizeFollowsDpiAndBackgroundIsWhite) {
  Figure f(1, 1);
  const RgbaImage img = Rasterize(f, 144, 72, 100);  // 2 in x 1 in
  EXPECT_EQ(img.width, 200);
  EXPECT_EQ(img.height, 100);
  ASSERT_EQ(img.pixels.size(), 200u * 100u * 4u);
  EXPECT_EQ(img.pixels[0], 255);
  EXPECT_EQ(img.pixels[3], 255);
}

TEST(Rasterize, PngRoundTripsThroughOpenImageIO) {
  Figure f(1, 1);
  f.At(0, 0).Line({0, 1}, {0, 1}, PaletteStyle(0), "line");
  const RgbaImage img = Rasterize(f, 200, 100, 72);
  const std::string png = EncodePng(img, 72);
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  const std::string dir = CHAMBERCAL_REPORT_TEST_OUT;
  MakeDirectories(dir);
  WriteFileAtomic(dir + "/roundtrip.png", png);
  OIIO::ImageBuf buf(dir + "/roundtrip.png");
  ASSERT_TRUE(buf.read(0, 0, true, OIIO::TypeDesc::UINT8)) << buf.geterror();
  EXPECT_EQ(buf.spec().width, img.width);
  EXPECT_EQ(buf.spec().height, img.height);
  // Plots are opaque (painted on white): written as RGB.
  ASSERT_EQ(buf.spec().nchannels, 3);
  std::vector<unsigned char> px(static_cast<size_t>(img.width) * img.height * 3);
  buf.get_pixels(OIIO::ROI::All(), OIIO::TypeDesc::UINT8, px.data());
  std::vector<unsigned char> rgb;
  for (size_t i = 0; i < img.pixels.size(); i += 4) {
    EXPECT_EQ(img.pixels[i + 3], 255) << "pixel " << i / 4 << " is not opaque";
    rgb.insert(rgb.end(), img.pixels.begin() + i, img.pixels.begin() + i + 3);
  }
  EXPECT_EQ(px, rgb);  // lossless
}

TEST(EncodePng, TranslucentPixelsKeepTheAlphaChannel) {
  RgbaImage img;
  img.width = 3;
  img.height = 2;
  img.pixels = {255, 0,  0,  255, 0,  255, 0,  128, 0,  0,  255, 0,
                10,  20, 30, 255, 40, 50,  60, 255, 70, 80, 90,  255};
  const std::string dir = CHAMBERCAL_REPORT_TEST_OUT;
  MakeDirectories(dir);
  WritePng(img, 72, dir + "/translucent.png");
  OIIO::ImageSpec config;  // read the straight alpha PNG stores, as written
  config.attribute("oiio:UnassociatedAlpha", 1);
  OIIO::ImageBuf buf(dir + "/translucent.png", 0, 0, nullptr, &config);
  ASSERT_TRUE(buf.read(0, 0, true, OIIO::TypeDesc::UINT8)) << buf.geterror();
  ASSERT_EQ(buf.spec().nchannels, 4);
  std::vector<unsigned char> px(img.pixels.size());
  buf.get_pixels(OIIO::ROI::All(), OIIO::TypeDesc::UINT8, px.data());
  EXPECT_EQ(px, img.pixels);
}

// ---------------------------------------------------------------- golden
// Tolerance: the goldens are rendered by the same code on the same platform,
// so the images are normally identical. Another cairo/pixman/FreeType build
// may change antialiased edge pixels by a few levels: channel differences
// above 0.125 (32/255) count as failures, and at most 1e-4 of the pixels
// (about 15 of a 576 x 260 image) may fail. A real regression (a moved tick,
// label or line) changes hundreds of pixels by far more.
constexpr float kFailThreshold = 0.125f;
constexpr double kMaxFailFraction = 1e-4;
constexpr double kGoldenDpi = 72;

void ExpectMatchesGolden(const NamedFigure& nf, const std::string& name) {
  const RgbaImage img = Rasterize(nf.figure, nf.width_pt, nf.height_pt, kGoldenDpi);
  const std::string golden = std::string(CHAMBERCAL_SOURCE_DIR) + "/report/testdata/" + name;
  const char* update = std::getenv("CHAMBERCAL_UPDATE_GOLDENS");
  if (update != nullptr && std::string(update) == "1") {
    WritePng(img, kGoldenDpi, golden);
    GTEST_SKIP() << "golden updated: " << golden;
  }
  ASSERT_TRUE(std::filesystem::exists(golden))
      << golden << " missing; run with CHAMBERCAL_UPDATE_GOLDENS=1 to create it";
  OIIO::ImageBuf expected(golden);
  ASSERT_TRUE(expected.read(0, 0, true, OIIO::TypeDesc::UINT8)) << expected.geterror();
  OIIO::ImageSpec spec(img.width, img.height, 4, OIIO::TypeDesc::UINT8);
  OIIO::ImageBuf actual(spec, const_cast<std::uint8_t*>(img.pixels.data()));
  ASSERT_EQ(expected.spec().width, img.width) << name;
  ASSERT_EQ(expected.spec().height, img.height) << name;
  // Colour channels only: goldens written before PNGs became RGB carry an
  // alpha channel, newer ones none; the plots are opaque either way.
  OIIO::ROI rgb_roi = actual.roi();
  rgb_roi.chbegin = 0;
  rgb_roi.chend = 3;
  const auto result = OIIO::ImageBufAlgo::compare(actual, expected, kFailThreshold, 0.02f, rgb_roi);
  ASSERT_FALSE(result.error);
  const double pixels = static_cast<double>(img.width) * img.height;
  const double fail_fraction = static_cast<double>(result.nfail) / pixels;
  if (fail_fraction > kMaxFailFraction) {
    const std::string dir = CHAMBERCAL_REPORT_TEST_OUT;
    MakeDirectories(dir);
    WritePng(img, kGoldenDpi, dir + "/actual_" + name);
    OIIO::ImageBuf diff = OIIO::ImageBufAlgo::absdiff(actual, expected, rgb_roi);
    diff = OIIO::ImageBufAlgo::mul(diff, {8.0f, 8.0f, 8.0f});
    diff.write(dir + "/diff_" + name);
  }
  EXPECT_LE(fail_fraction, kMaxFailFraction)
      << name << ": " << result.nfail << " pixels differ by more than " << kFailThreshold
      << " (max error " << result.maxerror << " at " << result.maxx << "," << result.maxy
      << "); rendered image and diff in " << CHAMBERCAL_REPORT_TEST_OUT;
}

// Every primitive of the plot layer in one figure: lines with all dashes,
// all markers (filled and hollow), error bars, a band, spans, a reference
// line, a legend, log axes, the x10^n multiplier, annotations, a note and
// non-ASCII text.
NamedFigure PrimitivesFigure() {
  NamedFigure nf;
  nf.width_pt = 576;
  nf.height_pt = 400;
  nf.figure = Figure(2, 2);
  nf.figure.SetTitle("Plot primitives: °C µg σ ±");
  Axes& a = nf.figure.At(0, 0);
  a.SetTitle("lines and markers");
  a.SetXLabel("x [°C]");
  a.SetYLabel("y [µg]");
  for (int i = 0; i < 7; ++i) {
    std::vector<double> x, y;
    for (int j = 0; j <= 8; ++j) {
      x.push_back(j);
      y.push_back(i + 0.3 * std::sin(j + i));
    }
    Style s = PaletteStyle(i);
    s.filled = i % 2 == 0;
    a.Line(x, y, s, "series " + std::to_string(i));
  }
  a.SetLegend(LegendLocation::kUpperLeft);
  Axes& b = nf.figure.At(0, 1);
  b.SetTitle("band, error bars, spans");
  b.SetXLabel("temperature [°C]");
  b.SetYLabel("bias [mg]");
  std::vector<double> x, y, lo, hi;
  for (int j = 0; j <= 40; ++j) {
    const double t = -40 + 125.0 * j / 40;
    x.push_back(t);
    y.push_back(0.002 * t * t - 0.1 * t + 30);
    lo.push_back(y.back() - 1.5);
    hi.push_back(y.back() + 1.5);
  }
  b.VSpan(-10, 10, HexColor("#56B4E9", 0.25), "span");
  b.Band(x, lo, hi, {0.45, 0.45, 0.45, 0.28}, "model ±1σ");
  Style model;
  model.color = NeutralColor();
  model.marker = MarkerShape::kNone;
  b.Line(x, y, model, "model");
  b.ErrorBars({-40, -20, 0, 25, 45, 65, 85}, {38, 33, 31, 29.5, 30, 33, 36.5},
              {1, 1.2, 0.8, 0.5, 0.9, 1.1, 1.3}, PaletteStyle(1), "fits");
  Style bad;
  bad.color = FailColor();
  bad.marker = MarkerShape::kCross;
  bad.marker_size_pt = 7;
  b.Markers({55}, {400}, bad, "clamped", false, true);
  Style limit;
  limit.color = FailColor();
  limit.marker = MarkerShape::kNone;
  limit.dash = DashPattern::kDashDot;
  b.HLine(40, limit, "limit");
  b.Annotate(0, 0.92, "P2", true, -10, 10);
  b.Annotate(60, 0.92, "too wide to fit", true, 59, 61);  // dropped: does not fit its span
  Axes& c = nf.figure.At(1, 0);
  c.SetTitle("log-log");
  c.SetXLog(true);
  c.SetYLog(true);
  c.SetXLabel("τ [s]");
  c.SetYLabel("σ(τ) [°/h]");
  std::vector<double> tau, adev;
  for (int j = 0; j <= 24; ++j) {
    tau.push_back(0.01 * std::pow(10, j / 4.0));
    adev.push_back(30 / std::sqrt(tau.back()) + 2 + 0.05 * std::sqrt(tau.back()));
  }
  c.Line(tau, adev, PaletteStyle(0), "x axis");
  Axes& d = nf.figure.At(1, 1);
  d.SetTitle("multiplier and note");
  d.SetXLabel("counts");
  d.Markers({1.5e6, 2.5e6, 3.1e6}, {2e-5, 3e-5, 2.5e-5}, PaletteStyle(3), "");
  d.SetNote("note text");
  return nf;
}

testing::SyntheticUnit GoldenUnit() {
  testing::SyntheticOptions o;
  o.not_converged_plateau = 5;
  return testing::MakeSyntheticUnit(o);
}

TEST(Golden, Primitives) { ExpectMatchesGolden(PrimitivesFigure(), "primitives.png"); }

TEST(Golden, TemperatureProfile) {
  const auto u = GoldenUnit();
  ExpectMatchesGolden(TemperatureProfileFigure(u.plateaus, &u.fit, 576), "temperature_profile.png");
}

TEST(Golden, AccelBias) {
  const auto u = GoldenUnit();
  ExpectMatchesGolden(ParameterFigure(Sensor::kAccel, ParamGroup::kBias, u.fit, u.model,
                                      Eigen::Vector3d::Zero(), 576),
                      "accel_bias.png");
}

TEST(Golden, GyroMisalignment) {
  const auto u = GoldenUnit();
  ExpectMatchesGolden(ParameterFigure(Sensor::kGyro, ParamGroup::kMisalignment, u.fit, u.model,
                                      Eigen::Vector3d::Zero(), 576),
                      "gyro_misalignment.png");
}

TEST(Golden, ResidualsCompensationAllan) {
  const auto u = GoldenUnit();
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
  const Limits limits = DefaultLimitsForClass("consumer");
  ExpectMatchesGolden(ResidualFigure(u.fit, q, 576), "residuals.png");
  ExpectMatchesGolden(CompensationFigure(q, limits, 576), "compensation.png");
  NamedFigure allan;
  ASSERT_TRUE(AllanFigure(q, &allan, 576));
  ExpectMatchesGolden(allan, "allan.png");
}

// The comparison itself must be able to fail: a figure with one series moved
// does not match the golden of the original.
TEST(Golden, ComparisonDetectsAChange) {
  const char* update = std::getenv("CHAMBERCAL_UPDATE_GOLDENS");
  if (update != nullptr && std::string(update) == "1") GTEST_SKIP();
  NamedFigure nf = PrimitivesFigure();
  nf.figure.At(1, 0).Line({0.1, 100}, {100, 3}, PaletteStyle(1), "extra");
  const RgbaImage img = Rasterize(nf.figure, nf.width_pt, nf.height_pt, kGoldenDpi);
  OIIO::ImageBuf expected(std::string(CHAMBERCAL_SOURCE_DIR) + "/report/testdata/primitives.png");
  ASSERT_TRUE(expected.read(0, 0, true, OIIO::TypeDesc::UINT8));
  OIIO::ImageSpec spec(img.width, img.height, 4, OIIO::TypeDesc::UINT8);
  OIIO::ImageBuf actual(spec, const_cast<std::uint8_t*>(img.pixels.data()));
  // Colour channels only: goldens written before PNGs became RGB carry an
  // alpha channel, newer ones none; the plots are opaque either way.
  OIIO::ROI rgb_roi = actual.roi();
  rgb_roi.chbegin = 0;
  rgb_roi.chend = 3;
  const auto result = OIIO::ImageBufAlgo::compare(actual, expected, kFailThreshold, 0.02f, rgb_roi);
  EXPECT_GT(static_cast<double>(result.nfail) / (img.width * img.height), kMaxFailFraction);
}

}  // namespace
}  // namespace chambercal::report
