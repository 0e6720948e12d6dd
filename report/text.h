// Text helpers of the report: HTML escaping, UTF-8 repair, base64 and number
// formatting for tables.
#pragma once

#include <string>
#include <string_view>

namespace chambercal::report {

// Replaces every invalid UTF-8 sequence (bad lead or continuation bytes,
// overlong forms, surrogates, code points above U+10FFFF) by U+FFFD and every
// C0 control character except tab and newline, and DEL, by U+FFFD. The
// result is valid UTF-8: cairo refuses invalid text and HTML must not carry it.
std::string SanitizeUtf8(std::string_view text);

// Escapes text for HTML element content and quoted attribute values:
// & < > " ' become &amp; &lt; &gt; &quot; &#39;. The text is sanitized first
// (SanitizeUtf8), so the output is always valid UTF-8.
std::string EscapeHtml(std::string_view text);

// Percent-encodes a relative path for an href/src attribute: every byte
// outside [A-Za-z0-9._~/-] becomes %XX, so a file or unit name cannot end the
// attribute or start a scheme ("javascript:").
std::string EncodeUrlPath(std::string_view path);

// Standard base64 (RFC 4648, with padding).
std::string Base64(std::string_view bytes);

// "v ± s" with the value rounded to the precision of the uncertainty
// (2 significant digits of s). When s is zero or not finite, v alone with
// `fallback_significant` significant digits.
std::string FormatWithSigma(double v, double s, int fallback_significant = 6);
// v with `significant` significant digits in fixed notation (scientific when
// |v| < 1e-4 or >= 1e9); "n/a" for non-finite values.
std::string FormatSignificant(double v, int significant);
// FormatSignificant() without trailing zeros after the decimal point
// ("90", "24.9", "0.05").
std::string FormatCompact(double v, int significant = 3);
// v with exactly `decimals` decimals; "n/a" for non-finite values.
std::string FormatFixed(double v, int decimals);

}  // namespace chambercal::report
