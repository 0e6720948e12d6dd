// Headless Chromium screenshot of a unit report: the page must render (no
// network, no scripts) with the verdict badge visible at the top. Skips when
// /usr/bin/chromium is not installed. The screenshot is kept in
// <build>/report/test_out/datasheet_screenshot.png for inspection.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <OpenImageIO/imagebuf.h>
#include <cstdlib>
#include <filesystem>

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

TEST(Chromium, ScreenshotOfTheReportShowsTheVerdict) {
  if (!fs::exists(kChromium)) GTEST_SKIP() << kChromium << " not installed";
  const std::string dir = std::string(CHAMBERCAL_REPORT_TEST_OUT) + "/chromium";
  std::error_code ec;
  fs::remove_all(dir, ec);
  MakeDirectories(dir);

  // A failing unit whose metadata tries to inject markup.
  testing::SyntheticOptions so;
  so.not_converged_plateau = 5;
  so.metadata["comment"] = "<script>alert(1)</script> \"quoted\" 'single'";
  const auto u = testing::MakeSyntheticUnit(so);
  ReportOptions o;
  o.use_profile = false;
  const std::string report_dir = dir + "/report";
  WriteReport(o, u.plateaus, u.fit, u.model, report_dir);

  const std::string profile_dir = dir + "/chromium-profile";  // new and empty
  MakeDirectories(profile_dir);
  const std::string shot = std::string(CHAMBERCAL_REPORT_TEST_OUT) + "/datasheet_screenshot.png";
  fs::remove(shot, ec);
  const std::string cmd =
      "timeout 90 " + std::string(kChromium) +
      " --headless --no-sandbox --disable-gpu --disable-quic --no-first-run"
      " --disable-background-networking --disable-component-update --disable-sync"
      " --user-data-dir=" +
      Quote(profile_dir) + " --screenshot=" + Quote(shot) + " --window-size=1200,2000 " +
      Quote("file://" + fs::absolute(report_dir).string() + "/index.html") + " > " +
      Quote(dir + "/chromium.log") + " 2>&1";
  const int rc = std::system(cmd.c_str());
  ASSERT_EQ(rc, 0) << "chromium failed; see " << dir << "/chromium.log";
  ASSERT_TRUE(fs::exists(shot));

  OIIO::ImageBuf img(shot);
  ASSERT_TRUE(img.read(0, 0, true, OIIO::TypeDesc::UINT8)) << img.geterror();
  EXPECT_EQ(img.spec().width, 1200);
  EXPECT_EQ(img.spec().height, 2000);
  // The FAIL badge (#c62828, about 190 x 90 px) is in the first 250 rows.
  EXPECT_GT(CountColour(img, 0, 250, 0xC6, 0x28, 0x28, 12), 8000);
  // No green PASS badge anywhere near the top.
  EXPECT_LT(CountColour(img, 0, 250, 0x1B, 0x7F, 0x3B, 12), 200);
  // Text rendered: the page is not blank below the header (dark pixels).
  EXPECT_GT(CountColour(img, 250, 2000, 0x1A, 0x1A, 0x1A, 40), 5000);
}

}  // namespace
}  // namespace chambercal::report
