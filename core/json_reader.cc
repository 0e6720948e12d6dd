#include "core/json_reader.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <utility>
#include <vector>

namespace chambercal {

JsonSyntaxError::JsonSyntaxError(long long line, int column, const std::string& message)
    : std::runtime_error("line " + std::to_string(line) + ", column " + std::to_string(column) +
                         ": " + message),
      line_(line),
      column_(column),
      message_(message) {}

namespace {

using Json = nlohmann::ordered_json;

class Reader {
 public:
  explicit Reader(std::string_view text)
      : begin_(text.data()), p_(text.data()), end_(text.data() + text.size()) {}

  Json Document() {
    if (end_ - p_ >= 3 && std::memcmp(p_, "\xEF\xBB\xBF", 3) == 0) p_ += 3;
    Json out;
    SkipSpace();
    Value(&out, 0);
    SkipSpace();
    if (p_ != end_) Fail("unexpected " + Describe() + " after the value");
    return out;
  }

 private:
  [[noreturn]] void Fail(const std::string& what) const { FailAt(p_, what); }
  [[noreturn]] void FailAt(const char* at, const std::string& what) const {
    long long line = 1;
    const char* line_start = begin_;
    for (const char* q = begin_; q < at; ++q) {
      if (*q == '\n') {
        ++line;
        line_start = q + 1;
      }
    }
    throw JsonSyntaxError(line, static_cast<int>(at - line_start) + 1, what);
  }
  std::string Describe() const {
    if (p_ == end_) return "end of text";
    const unsigned char c = static_cast<unsigned char>(*p_);
    if (c >= 0x20 && c < 0x7F) return std::string("'") + static_cast<char>(c) + "'";
    static const char kHex[] = "0123456789ABCDEF";
    return std::string("byte 0x") + kHex[c >> 4] + kHex[c & 15];
  }

  void SkipSpace() {
    while (p_ != end_ && (*p_ == ' ' || *p_ == '\n' || *p_ == '\r' || *p_ == '\t')) ++p_;
  }

  void Value(Json* out, int depth) {
    if (p_ == end_) Fail("unexpected end of text, expected a value");
    switch (*p_) {
      case '{':
        Object(out, depth + 1);
        return;
      case '[':
        Array(out, depth + 1);
        return;
      case '"': {
        std::string s;
        String(&s);
        *out = std::move(s);
        return;
      }
      case 't':
        Literal("true");
        *out = true;
        return;
      case 'f':
        Literal("false");
        *out = false;
        return;
      case 'n':
        Literal("null");
        *out = nullptr;
        return;
      default:
        if (*p_ == '-' || (*p_ >= '0' && *p_ <= '9')) {
          Number(out);
          return;
        }
        Fail("unexpected " + Describe() + ", expected a value");
    }
  }

  void Literal(const char* word) {
    const size_t n = std::strlen(word);
    if (static_cast<size_t>(end_ - p_) < n || std::memcmp(p_, word, n) != 0) {
      Fail("invalid literal, expected '" + std::string(word) + "'");
    }
    p_ += n;
  }

  void Enter(int depth) const {
    if (depth > kMaxJsonDepth) {
      Fail("nested deeper than " + std::to_string(kMaxJsonDepth) + " arrays and objects");
    }
  }

  // The values of an array (the members of an object) are gathered on a
  // stack shared by all levels, then moved into a container of their number:
  // growing each container as its values came reallocated and moved it
  // several times (fit.json holds thousands of arrays of 12 numbers), and
  // object members, whose names are const, were copied on each move.
  void Array(Json* out, int depth) {
    Enter(depth);
    ++p_;  // '['
    SkipSpace();
    if (p_ != end_ && *p_ == ']') {
      ++p_;
      *out = Json::array();
      return;
    }
    const size_t base = items_.size();
    while (true) {
      Json v;
      Value(&v, depth);
      items_.push_back(std::move(v));
      SkipSpace();
      if (p_ != end_ && *p_ == ',') {
        ++p_;
        SkipSpace();
        continue;
      }
      if (p_ != end_ && *p_ == ']') {
        ++p_;
        break;
      }
      Fail("unexpected " + Describe() + " in an array, expected ',' or ']'");
    }
    *out = Json::array();
    auto& items = out->get_ref<Json::array_t&>();
    items.reserve(items_.size() - base);
    for (size_t i = base; i < items_.size(); ++i) items.push_back(std::move(items_[i]));
    items_.resize(base);
  }

  void Object(Json* out, int depth) {
    Enter(depth);
    ++p_;  // '{'
    SkipSpace();
    if (p_ != end_ && *p_ == '}') {
      ++p_;
      *out = Json::object();
      return;
    }
    const size_t base = members_.size();
    while (true) {
      if (p_ == end_ || *p_ != '"') Fail("unexpected " + Describe() + ", expected a member name");
      std::string key;
      String(&key);
      SkipSpace();
      if (p_ == end_ || *p_ != ':') Fail("unexpected " + Describe() + ", expected ':'");
      ++p_;
      SkipSpace();
      Json v;
      Value(&v, depth);
      members_.emplace_back(std::move(key), std::move(v));
      SkipSpace();
      if (p_ != end_ && *p_ == ',') {
        ++p_;
        SkipSpace();
        continue;
      }
      if (p_ != end_ && *p_ == '}') {
        ++p_;
        break;
      }
      Fail("unexpected " + Describe() + " in an object, expected ',' or '}'");
    }
    *out = Json::object();
    // ordered_map is a vector of (name, value) pairs.
    auto& members = static_cast<std::vector<std::pair<const std::string, Json>>&>(
        out->get_ref<Json::object_t&>());
    members.reserve(members_.size() - base);
    for (size_t i = base; i < members_.size(); ++i) {
      auto& [key, value] = members_[i];
      // A later duplicate replaces the value of the first, in its place.
      auto same = members.begin();
      while (same != members.end() && same->first != key) ++same;
      if (same != members.end()) {
        same->second = std::move(value);
      } else {
        members.emplace_back(std::move(key), std::move(value));
      }
    }
    members_.resize(base);
  }

  static int Hex(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  }
  // The 4 hex digits after "\u" at p_ (p_ on the 'u').
  unsigned CodeUnit() {
    const char* at = p_ - 1;
    if (end_ - p_ < 5) FailAt(at, "incomplete \\u escape");
    unsigned v = 0;
    for (int i = 1; i <= 4; ++i) {
      const int h = Hex(p_[i]);
      if (h < 0) FailAt(at, "\\u must be followed by 4 hex digits");
      v = v * 16 + static_cast<unsigned>(h);
    }
    p_ += 5;
    return v;
  }
  static void AppendUtf8(unsigned cp, std::string* s) {
    if (cp < 0x80) {
      s->push_back(static_cast<char>(cp));
    } else if (cp < 0x800) {
      s->push_back(static_cast<char>(0xC0 | (cp >> 6)));
      s->push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    } else if (cp < 0x10000) {
      s->push_back(static_cast<char>(0xE0 | (cp >> 12)));
      s->push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
      s->push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    } else {
      s->push_back(static_cast<char>(0xF0 | (cp >> 18)));
      s->push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
      s->push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
      s->push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    }
  }
  // Length of the well-formed UTF-8 sequence at q (lead byte >= 0x80), 0 if
  // it is not one (RFC 3629: no overlong forms, no surrogates, at most
  // U+10FFFF).
  size_t Utf8Length(const char* q) const {
    const auto b = [&](ptrdiff_t i) {
      return q + i < end_ ? static_cast<unsigned char>(q[i]) : 0u;
    };
    const auto cont = [&](ptrdiff_t i, unsigned lo = 0x80, unsigned hi = 0xBF) {
      return b(i) >= lo && b(i) <= hi;
    };
    const unsigned c = b(0);
    if (c >= 0xC2 && c <= 0xDF) return cont(1) ? 2 : 0;
    if (c == 0xE0) return cont(1, 0xA0) && cont(2) ? 3 : 0;
    if ((c >= 0xE1 && c <= 0xEC) || c == 0xEE || c == 0xEF) return cont(1) && cont(2) ? 3 : 0;
    if (c == 0xED) return cont(1, 0x80, 0x9F) && cont(2) ? 3 : 0;
    if (c == 0xF0) return cont(1, 0x90) && cont(2) && cont(3) ? 4 : 0;
    if (c >= 0xF1 && c <= 0xF3) return cont(1) && cont(2) && cont(3) ? 4 : 0;
    if (c == 0xF4) return cont(1, 0x80, 0x8F) && cont(2) && cont(3) ? 4 : 0;
    return 0;
  }

  void String(std::string* s) {
    const char* open = p_;
    ++p_;  // '"'
    s->clear();
    while (true) {
      const char* run = p_;
      while (p_ != end_) {
        const unsigned char c = static_cast<unsigned char>(*p_);
        if (c == '"' || c == '\\' || c < 0x20 || c >= 0x80) break;
        ++p_;
      }
      s->append(run, static_cast<size_t>(p_ - run));
      if (p_ == end_) FailAt(open, "string without its closing '\"'");
      const unsigned char c = static_cast<unsigned char>(*p_);
      if (c == '"') {
        ++p_;
        return;
      }
      if (c < 0x20) Fail("control character " + Describe() + " in a string (escape it)");
      if (c >= 0x80) {
        const size_t n = Utf8Length(p_);
        if (n == 0) Fail("invalid UTF-8 (" + Describe() + ") in a string");
        s->append(p_, n);
        p_ += n;
        continue;
      }
      // Backslash.
      ++p_;
      if (p_ == end_) FailAt(p_ - 1, "incomplete escape");
      switch (*p_) {
        case '"':
        case '\\':
        case '/':
          s->push_back(*p_++);
          break;
        case 'b':
          s->push_back('\b');
          ++p_;
          break;
        case 'f':
          s->push_back('\f');
          ++p_;
          break;
        case 'n':
          s->push_back('\n');
          ++p_;
          break;
        case 'r':
          s->push_back('\r');
          ++p_;
          break;
        case 't':
          s->push_back('\t');
          ++p_;
          break;
        case 'u': {
          const char* at = p_ - 1;
          unsigned cp = CodeUnit();
          if (cp >= 0xDC00 && cp <= 0xDFFF) FailAt(at, "\\u escape of a lone low surrogate");
          if (cp >= 0xD800 && cp <= 0xDBFF) {
            if (end_ - p_ < 2 || p_[0] != '\\' || p_[1] != 'u') {
              FailAt(at, "\\u escape of a high surrogate without its low surrogate");
            }
            ++p_;
            const unsigned lo = CodeUnit();
            if (lo < 0xDC00 || lo > 0xDFFF) {
              FailAt(at, "\\u escape of a high surrogate without its low surrogate");
            }
            cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
          }
          AppendUtf8(cp, s);
          break;
        }
        default:
          FailAt(p_ - 1, "invalid escape " + std::string("\\") + Describe());
      }
    }
  }

  void Number(Json* out) {
    const char* start = p_;
    const auto digit = [&] { return p_ != end_ && *p_ >= '0' && *p_ <= '9'; };
    const bool negative = *p_ == '-';
    if (negative) ++p_;
    if (!digit()) Fail("invalid number: expected a digit");
    if (*p_ == '0') {
      ++p_;
      if (digit()) Fail("invalid number: leading zero");
    } else {
      while (digit()) ++p_;
    }
    bool integer = true;
    if (p_ != end_ && *p_ == '.') {
      integer = false;
      ++p_;
      if (!digit()) Fail("invalid number: expected a digit after '.'");
      while (digit()) ++p_;
    }
    if (p_ != end_ && (*p_ == 'e' || *p_ == 'E')) {
      integer = false;
      ++p_;
      if (p_ != end_ && (*p_ == '+' || *p_ == '-')) ++p_;
      if (!digit()) Fail("invalid number: expected a digit in the exponent");
      while (digit()) ++p_;
    }
    if (integer) {
      if (negative) {
        int64_t v = 0;
        const auto r = std::from_chars(start, p_, v);
        if (r.ec == std::errc() && r.ptr == p_) {
          *out = v;
          return;
        }
      } else {
        uint64_t v = 0;
        const auto r = std::from_chars(start, p_, v);
        if (r.ec == std::errc() && r.ptr == p_) {
          *out = v;
          return;
        }
      }
      // Beyond 64 bits: a double, as nlohmann does.
    }
    double v = 0;
    const auto r = std::from_chars(start, p_, v);
    if (r.ec == std::errc::result_out_of_range) {
      // Overflow is an error below; underflow reads as strtod rounds it
      // (to a subnormal or zero).
      const std::string copy(start, p_);
      v = std::strtod(copy.c_str(), nullptr);
    } else if (r.ec != std::errc() || r.ptr != p_) {
      FailAt(start, "invalid number");
    }
    if (!std::isfinite(v)) {
      // (At most 40 characters of it: the message is one line.)
      const size_t n = static_cast<size_t>(p_ - start);
      FailAt(start, "number " + std::string(start, std::min<size_t>(n, 40)) +
                        (n > 40 ? "..." : "") + " overflows a double");
    }
    *out = v;
  }

  const char* begin_;
  const char* p_;
  const char* end_;
  std::vector<Json> items_;                            // see Array
  std::vector<std::pair<std::string, Json>> members_;  // see Object
};

}  // namespace

nlohmann::ordered_json ReadJson(std::string_view text) { return Reader(text).Document(); }

}  // namespace chambercal
