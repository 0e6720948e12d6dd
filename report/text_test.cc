#include "report/text.h"

#include <gtest/gtest.h>

#include <cmath>

namespace chambercal::report {
namespace {

TEST(EscapeHtml, EscapesTheFiveSpecialCharacters) {
  EXPECT_EQ(EscapeHtml("<script>alert(1)</script>"), "&lt;script&gt;alert(1)&lt;/script&gt;");
  EXPECT_EQ(EscapeHtml("a & b \"c\" 'd'"), "a &amp; b &quot;c&quot; &#39;d&#39;");
  EXPECT_EQ(EscapeHtml("&amp;"), "&amp;amp;");  // escaping is not idempotent on purpose
  EXPECT_EQ(EscapeHtml("25 °C ± 0.1 µg σ"), "25 °C ± 0.1 µg σ");
}

TEST(EscapeHtml, AttributeBreakoutIsNeutralised) {
  const std::string evil = "\" onmouseover=\"alert(1)\" x='";
  const std::string out = EscapeHtml(evil);
  EXPECT_EQ(out.find('"'), std::string::npos);
  EXPECT_EQ(out.find('\''), std::string::npos);
  EXPECT_EQ(out.find('<'), std::string::npos);
}

TEST(SanitizeUtf8, KeepsValidTextAndReplacesInvalidBytes) {
  EXPECT_EQ(SanitizeUtf8("plain °C µ σ ✓ 𝄞"), "plain °C µ σ ✓ 𝄞");
  const std::string fffd = "\xEF\xBF\xBD";
  EXPECT_EQ(SanitizeUtf8("a\xFF"
                         "b"),
            "a" + fffd + "b");                                             // invalid lead byte
  EXPECT_EQ(SanitizeUtf8("\xC3"), fffd);                                   // truncated sequence
  EXPECT_EQ(SanitizeUtf8("\xC0\xAF"), fffd + fffd);                        // overlong '/'
  EXPECT_EQ(SanitizeUtf8("\xED\xA0\x80"), fffd + fffd + fffd);             // UTF-16 surrogate
  EXPECT_EQ(SanitizeUtf8("\xF4\x90\x80\x80"), fffd + fffd + fffd + fffd);  // > U+10FFFF
  EXPECT_EQ(SanitizeUtf8(std::string("a\0b", 3)), "a" + fffd + "b");       // control characters
  EXPECT_EQ(SanitizeUtf8("tab\tnewline\n"), "tab\tnewline\n");
}

TEST(EncodeUrlPath, EncodesEverythingThatCouldEndAnAttribute) {
  EXPECT_EQ(EncodeUrlPath("unit-1/report/index.html"), "unit-1/report/index.html");
  EXPECT_EQ(EncodeUrlPath("a b\"c<d>'e"), "a%20b%22c%3Cd%3E%27e");
  EXPECT_EQ(EncodeUrlPath("javascript:alert(1)"), "javascript%3Aalert%281%29");
  EXPECT_EQ(EncodeUrlPath("µ"), "%C2%B5");
}

TEST(Base64, MatchesRfc4648TestVectors) {
  EXPECT_EQ(Base64(""), "");
  EXPECT_EQ(Base64("f"), "Zg==");
  EXPECT_EQ(Base64("fo"), "Zm8=");
  EXPECT_EQ(Base64("foo"), "Zm9v");
  EXPECT_EQ(Base64("foob"), "Zm9vYg==");
  EXPECT_EQ(Base64("fooba"), "Zm9vYmE=");
  EXPECT_EQ(Base64("foobar"), "Zm9vYmFy");
  EXPECT_EQ(Base64(std::string("\xFF\x00\x80", 3)), "/wCA");
}

TEST(Format, ValueWithSigmaUsesTheSigmasPrecision) {
  EXPECT_EQ(FormatWithSigma(16384.2345, 0.52), "16384.23 ± 0.52");
  EXPECT_EQ(FormatWithSigma(16384.2345, 52), "16384 ± 52");
  EXPECT_EQ(FormatWithSigma(0.001234, 0.000031), "0.001234 ± 0.000031");
  EXPECT_EQ(FormatWithSigma(-0.0001, 0.5), "0.00 ± 0.50");  // no "-0.00"
  EXPECT_EQ(FormatWithSigma(3.14159, 0), "3.14159");
  EXPECT_EQ(FormatWithSigma(NAN, 1), "n/a");
}

TEST(Format, SignificantAndCompact) {
  EXPECT_EQ(FormatSignificant(90, 3), "90.0");
  EXPECT_EQ(FormatCompact(90, 3), "90");
  EXPECT_EQ(FormatCompact(24.94, 3), "24.9");
  EXPECT_EQ(FormatCompact(0.05, 3), "0.05");
  EXPECT_EQ(FormatCompact(1234567, 3), "1234567");
  EXPECT_EQ(FormatCompact(2.5e-6, 3), "2.50e-06");
  EXPECT_EQ(FormatCompact(0, 3), "0");
  EXPECT_EQ(FormatFixed(-0.0004, 2), "0.00");
}

}  // namespace
}  // namespace chambercal::report
