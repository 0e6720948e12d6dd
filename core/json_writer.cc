#include "core/json_writer.h"

#include <array>
#include <charconv>
#include <cmath>
#include <nlohmann/json.hpp>

namespace chambercal {

// nlohmann's layout with an indent of one: "{" then, for each member, a line
// break (",\n" after the first), the indent of its depth and `"name": `;
// after the last, a line break and the container's own indent before "}".
// An empty container is "{}" or "[]".
void JsonWriter::Prefix() {
  if (stack_.empty()) return;
  Frame& f = stack_.back();
  out_ += f.count++ == 0 ? "\n" : ",\n";
  out_.append(stack_.size(), ' ');
  if (f.object) {
    f.name = pending_name_;
    Escaped(pending_name_);
    out_ += ": ";
  }
}

JsonWriter& JsonWriter::BeginObject() {
  Prefix();
  out_ += '{';
  stack_.push_back({true, 0, {}});
  return *this;
}

JsonWriter& JsonWriter::BeginArray() {
  Prefix();
  out_ += '[';
  stack_.push_back({false, 0, {}});
  return *this;
}

JsonWriter& JsonWriter::EndObject() { return End('}'); }
JsonWriter& JsonWriter::EndArray() { return End(']'); }

JsonWriter& JsonWriter::End(char bracket) {
  const bool empty = stack_.back().count == 0;
  stack_.pop_back();
  if (!empty) {
    out_ += '\n';
    out_.append(stack_.size(), ' ');
  }
  out_ += bracket;
  return *this;
}

JsonWriter& JsonWriter::Key(std::string_view name) {
  pending_name_ = name;
  return *this;
}

JsonWriter& JsonWriter::Null() {
  Prefix();
  out_ += "null";
  return *this;
}

JsonWriter& JsonWriter::Bool(bool v) {
  Prefix();
  out_ += v ? "true" : "false";
  return *this;
}

template <typename T>
JsonWriter& JsonWriter::Integer(T v) {
  Prefix();
  std::array<char, 24> buf;
  out_.append(buf.data(), std::to_chars(buf.data(), buf.data() + buf.size(), v).ptr);
  return *this;
}

JsonWriter& JsonWriter::Int(long long v) { return Integer(v); }
JsonWriter& JsonWriter::UInt(unsigned long long v) { return Integer(v); }

JsonWriter& JsonWriter::Double(double v) {
  Prefix();
  if (!std::isfinite(v)) {
    RecordNonFinite();
    out_ += "null";
    return *this;
  }
  // nlohmann's own conversion (serializer::dump_float), into a buffer of the
  // size it uses.
  std::array<char, 64> buf;
  out_.append(buf.data(), nlohmann::detail::to_chars(buf.data(), buf.data() + buf.size(), v));
  return *this;
}

JsonWriter& JsonWriter::String(std::string_view v) {
  Prefix();
  Escaped(v);
  return *this;
}

void JsonWriter::Escaped(std::string_view s) {
  // Printable ASCII other than '"' and '\\' is written as it is; anything
  // else (escapes, UTF-8, invalid bytes) by nlohmann's escaping.
  bool plain = true;
  for (const char c : s) {
    const auto u = static_cast<unsigned char>(c);
    plain = plain && u >= 0x20 && u < 0x7F && c != '"' && c != '\\';
  }
  if (plain) {
    out_ += '"';
    out_ += s;
    out_ += '"';
    return;
  }
  out_ += nlohmann::ordered_json(std::string(s))
              .dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
}

void JsonWriter::RecordNonFinite() {
  if (non_finite_pointer_) return;
  std::string pointer;
  for (const Frame& f : stack_) {
    pointer += '/';
    if (f.object) {
      pointer += f.name;
    } else {
      pointer += std::to_string(f.count - 1);
    }
  }
  non_finite_pointer_ = std::move(pointer);
}

std::string JsonWriter::Finish() {
  out_ += '\n';
  return std::move(out_);
}

}  // namespace chambercal
