// Headless Chromium on a unit report: a screenshot of the whole page must
// show the verdict badge at the top and the plots below (the PNGs beside
// index.html load from file://, nothing from the network); the DOM Chromium
// builds from the page must hold the unit's hostile metadata as text, never as
// an element. Skips when /usr/bin/chromium is not installed
// (scripts/install-deps.sh --test installs it). The screenshot is kept in
// <build>/report/test_out/datasheet_screenshot.png for inspection.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <OpenImageIO/imagebuf.h>
#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "report/report.h"
#include "report/testing/synthetic.h"

namespace chambercal::report {
namespace {
namespace fs = std::filesystem;

constexpr const char* kChromium = "/usr/bin/chromium";

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) {
    if (c == '\'') {
      q += "'\\''";
    } else {
      q += c;
    }
  }
  return q + "'";
}

// Pixels of `img` in rows [y0, y1) within `tol` (0..255) of an sRGB colour.
long CountColour(const OIIO::ImageBuf& img, int y0, int y1, int r, int g, int b, int tol) {
  const OIIO::ImageSpec& spec = img.spec();
  std::vector<unsigned char> px(static_cast<size_t>(spec.width) * spec.height * spec.nchannels);
  img.get_pixels(OIIO::ROI::All(), OIIO::TypeDesc::UINT8, px.data());
  long n = 0;
  for (int y = std::max(0, y0); y < std::min(spec.height, y1); ++y) {
    for (int x = 0; x < spec.width; ++x) {
      const unsigned char* p = &px[(static_cast<size_t>(y) * spec.width + x) * spec.nchannels];
      if (std::abs(p[0] - r) <= tol && std::abs(p[1] - g) <= tol && std::abs(p[2] - b) <= tol) ++n;
    }
  }
  return n;
}

// Flags for a headless run that touches nothing but the page and its profile.
// Its standard output goes to `out`, its messages to `log`.
std::string ChromiumCommand(const std::string& profile_dir, const std::string& args,
                            const std::string& url, const std::string& out,
                            const std::string& log) {
  return "timeout 90 " + std::string(kChromium) +
         " --headless --no-sandbox --disable-gpu --disable-quic --no-first-run"
         " --disable-background-networking --disable-component-update --disable-sync"
         " --hide-scrollbars --user-data-dir=" +
         Quote(profile_dir) + " " + args + " " + Quote(url) + " > " + Quote(out) + " 2> " +
         Quote(log);
}

constexpr const char* kHostileComment = "<script>alert(1)</script> \"quoted\" 'single'";

// A failing unit (plateau 5 did not converge) whose metadata tries to inject
// markup; returns the URL of its index.html.
std::string WriteHostileFailingReport(const std::string& dir) {
  testing::SyntheticOptions so;
  so.not_converged_plateau = 5;
  so.metadata["comment"] = kHostileComment;
  const auto u = testing::MakeSyntheticUnit(so);
  ReportOptions o;
  o.use_profile = false;
  const std::string report_dir = dir + "/report";
  WriteReport(o, u.plateaus, u.fit, u.model, report_dir);
  return "file://" + fs::absolute(report_dir).string() + "/index.html";
}

std::string FreshDir(const std::string& name) {
  const std::string dir = std::string(CHAMBERCAL_REPORT_TEST_OUT) + "/" + name;
  std::error_code ec;
  fs::remove_all(dir, ec);
  MakeDirectories(dir + "/chromium-profile");  // a new and empty profile
  return dir;
}

TEST(Chromium, ScreenshotOfTheReportShowsTheVerdictAndThePlots) {
  if (!fs::exists(kChromium)) GTEST_SKIP() << kChromium << " not installed";
  const std::string dir = FreshDir("chromium");
  const std::string url = WriteHostileFailingReport(dir);
  const std::string shot = std::string(CHAMBERCAL_REPORT_TEST_OUT) + "/datasheet_screenshot.png";
  std::error_code ec;
  fs::remove(shot, ec);
  // 1200 px wide (the page's 1100 px column and margins) and tall enough for
  // the whole page of the synthetic unit (about 9400 px).
  constexpr int kWidth = 1200, kHeight = 10000;
  const int rc = std::system(ChromiumCommand(dir + "/chromium-profile",
                                             "--screenshot=" + Quote(shot) +
                                                 " --window-size=" + std::to_string(kWidth) + "," +
                                                 std::to_string(kHeight),
                                             url, dir + "/chromium.out", dir + "/chromium.log")
                                 .c_str());
  ASSERT_EQ(rc, 0) << "chromium failed; see " << dir << "/chromium.log";
  ASSERT_TRUE(fs::exists(shot));

  OIIO::ImageBuf img(shot);
  ASSERT_TRUE(img.read(0, 0, true, OIIO::TypeDesc::UINT8)) << img.geterror();
  EXPECT_EQ(img.spec().width, kWidth);
  EXPECT_EQ(img.spec().height, kHeight);
  // The FAIL badge (#c62828, about 190 x 90 px) is in the first 250 rows.
  EXPECT_GT(CountColour(img, 0, 250, 0xC6, 0x28, 0x28, 12), 8000);
  // No green PASS badge anywhere near the top.
  EXPECT_LT(CountColour(img, 0, 250, 0x1B, 0x7F, 0x3B, 12), 200);
  // Text rendered: the page is not blank below the header (dark pixels).
  EXPECT_GT(CountColour(img, 250, 2000, 0x1A, 0x1A, 0x1A, 40), 5000);
  // The plots loaded and are drawn: the tables use neither palette colour,
  // the plots use both for lines, markers and error bars (blue #0072B2,
  // vermillion #D55E00; a missing image would leave at most its border).
  EXPECT_GT(CountColour(img, 2000, kHeight, 0x00, 0x72, 0xB2, 24), 3000);
  EXPECT_GT(CountColour(img, 2000, kHeight, 0xD5, 0x5E, 0x00, 24), 3000);
  // Nothing is drawn over the right margin (no scroll bar, no overflowing
  // table): the last 40 columns are the page background.
  const OIIO::ImageSpec& spec = img.spec();
  std::vector<unsigned char> px(static_cast<size_t>(spec.width) * spec.height * spec.nchannels);
  img.get_pixels(OIIO::ROI::All(), OIIO::TypeDesc::UINT8, px.data());
  long off_background = 0;
  for (int y = 0; y < spec.height; ++y) {
    for (int x = spec.width - 40; x < spec.width; ++x) {
      const unsigned char* p = &px[(static_cast<size_t>(y) * spec.width + x) * spec.nchannels];
      const unsigned char* ref = &px[static_cast<size_t>(y) * spec.width * spec.nchannels];
      off_background += p[0] != ref[0] || p[1] != ref[1] || p[2] != ref[2];
    }
  }
  EXPECT_EQ(off_background, 0);
}

TEST(Chromium, HostileMetadataIsTextInTheBrowsersDom) {
  if (!fs::exists(kChromium)) GTEST_SKIP() << kChromium << " not installed";
  const std::string dir = FreshDir("chromium_dom");
  const std::string url = WriteHostileFailingReport(dir);
  const std::string dom_file = dir + "/dom.html";
  const int rc = std::system(
      ChromiumCommand(dir + "/chromium-profile", "--dump-dom", url, dom_file, dir + "/chromium.log")
          .c_str());
  ASSERT_EQ(rc, 0) << "chromium failed; see " << dir << "/chromium.log";
  std::string dom = ReadFile(dom_file);
  ASSERT_NE(dom.find("</html>"), std::string::npos) << "no DOM in " << dom_file;
  std::string lower = dom;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  // Chromium parsed the page: an injected element would be serialised as a
  // tag, the escaped text is serialised escaped again.
  EXPECT_EQ(lower.find("<script"), std::string::npos);
  EXPECT_NE(dom.find("&lt;script&gt;alert(1)&lt;/script&gt; \"quoted\" 'single'"),
            std::string::npos);
}

}  // namespace
}  // namespace chambercal::report
