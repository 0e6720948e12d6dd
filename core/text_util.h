// Small text helpers shared by the CSV readers.
#pragma once

#include <charconv>
#include <string>
#include <string_view>
#include <vector>

namespace chambercal {

// Strips a leading UTF-8 byte order mark.
std::string_view StripBom(std::string_view text);
// Trims spaces, tabs and a trailing '\r'.
std::string_view Trim(std::string_view s);
// Splits on `delim`, keeping empty fields.
std::vector<std::string_view> SplitFields(std::string_view line, char delim);
// Parses a whole field as a finite double (std::from_chars); false on junk,
// empty, NaN or Inf.
bool ParseDouble(std::string_view s, double* out);
bool ParseInt(std::string_view s, long long* out);

// Formats a double so that it reads back to the same value (shortest
// round-trip form, locale independent).
std::string FormatDouble(double v);

// `s` with its control characters (line breaks, tabs, ...) replaced by
// blanks: text from an artifact written into one line of a generated file
// (a comment), where a line break would start a line of its own.
std::string OneLine(std::string_view s);

}  // namespace chambercal
