// Reads JSON text into nlohmann's ordered document (the artifacts' type,
// core-internal: nlohmann is a private dependency of chambercal_core),
// the value nlohmann::ordered_json::parse builds, about three times as fast:
// the stages read artifacts of several hundred KB, mostly numbers, which
// nlohmann's lexer gathers character by character and hands to strtod.
//
// The same document as nlohmann (RFC 8259): integers without fraction or
// exponent are int64 when negative and uint64 otherwise, others (and integers
// beyond those ranges) double, correctly rounded (std::from_chars); a number
// that overflows double is an error; strings are checked to be UTF-8, \u
// escapes (surrogate pairs included) become UTF-8; a later duplicate key
// replaces the value of the first in its place; a leading UTF-8 byte order
// mark is skipped. Unlike nlohmann, nesting deeper than kMaxJsonDepth is an
// error (nothing chambercal writes comes near it).
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>

namespace chambercal {

inline constexpr int kMaxJsonDepth = 512;

// Where and why the text is not JSON: what() is "line L, column C: " and
// message(). line and column are 1-based (the column counts bytes).
class JsonSyntaxError : public std::runtime_error {
 public:
  JsonSyntaxError(long long line, int column, const std::string& message);
  long long line() const { return line_; }
  int column() const { return column_; }
  const std::string& message() const { return message_; }

 private:
  long long line_;
  int column_;
  std::string message_;
};

// Throws JsonSyntaxError.
nlohmann::ordered_json ReadJson(std::string_view text);

}  // namespace chambercal
