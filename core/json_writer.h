// Writes JSON text straight from values, the text nlohmann's
// dump(1, ' ', false, error_handler_t::replace) gives for the document they
// would make (one space of indent per level, members in the order written,
// doubles as nlohmann's shortest round-trip form, invalid UTF-8 in strings
// written as U+FFFD), without building the document first (fit.json runs to
// several hundred KB).
//
//   JsonWriter w;
//   w.BeginObject().Field("format", "chambercal/fit/1").Key("plateaus").BeginArray();
//   ...
//   w.EndArray().EndObject();
//   if (w.non_finite()) ...;  // JSON has no NaN or Inf
//   std::string text = w.Finish();
//
// A name passed to Key or Field must stay alive until its value is complete
// (the writer keeps a view of it for non_finite_pointer()).
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace chambercal {

class JsonWriter {
 public:
  JsonWriter& BeginObject();
  JsonWriter& EndObject();
  JsonWriter& BeginArray();
  JsonWriter& EndArray();
  // Inside an object: the name of the value that follows.
  JsonWriter& Key(std::string_view name);

  JsonWriter& Null();
  JsonWriter& Bool(bool v);
  JsonWriter& Int(long long v);
  JsonWriter& UInt(unsigned long long v);
  // A NaN or an infinity is written as null (as nlohmann does) and recorded:
  // see non_finite().
  JsonWriter& Double(double v);
  JsonWriter& String(std::string_view v);

  // Key(name) and the value, by its type.
  JsonWriter& Field(std::string_view name, bool v) { return Key(name).Bool(v); }
  JsonWriter& Field(std::string_view name, int v) { return Key(name).Int(v); }
  JsonWriter& Field(std::string_view name, long long v) { return Key(name).Int(v); }
  JsonWriter& Field(std::string_view name, double v) { return Key(name).Double(v); }
  JsonWriter& Field(std::string_view name, std::string_view v) { return Key(name).String(v); }
  JsonWriter& Field(std::string_view name, const char* v) { return Key(name).String(v); }
  JsonWriter& Field(std::string_view name, const std::string& v) { return Key(name).String(v); }

  // Whether a NaN or infinity was written, and the JSON pointer of the first
  // ("/plateaus/0/accel/cost"; names unescaped, as chambercal's messages
  // give them).
  bool non_finite() const { return non_finite_pointer_.has_value(); }
  const std::string& non_finite_pointer() const { return *non_finite_pointer_; }

  // The text with a final line break (every container closed).
  std::string Finish();

 private:
  struct Frame {
    bool object = false;
    size_t count = 0;       // values written in it
    std::string_view name;  // object: the name of the current member
  };
  // Separator, indent and name before a value.
  void Prefix();
  // Int and UInt.
  template <typename T>
  JsonWriter& Integer(T v);
  // Closes the innermost container with its bracket.
  JsonWriter& End(char bracket);
  void RecordNonFinite();
  void Escaped(std::string_view s);

  std::string out_;
  std::vector<Frame> stack_;
  std::string_view pending_name_;
  std::optional<std::string> non_finite_pointer_;
};

}  // namespace chambercal
