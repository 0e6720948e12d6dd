#include "ingest/log_reader.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <exception>
#include <mutex>
#include <thread>

#include "core/text_util.h"

namespace chambercal::ingest {

const char* FieldName(Field f) {
  static const char* kNames[kNumFields] = {"t",  "temp_c", "ax", "ay",   "az",
                                           "gx", "gy",     "gz", "pose", "chamber_c"};
  return kNames[static_cast<int>(f)];
}

ColumnMapping ColumnMapping::ImuTk(Field sensor_first_field) {
  ColumnMapping m;
  m.delimiter = ' ';
  m.header = false;
  for (auto& s : m.source) s = "-";
  m.source[static_cast<int>(Field::kT)] = "#1";
  const int first = static_cast<int>(sensor_first_field);
  for (int i = 0; i < 3; ++i) m.source[first + i] = "#" + std::to_string(i + 2);
  return m;
}

namespace {

// ------------------------------------------------------------ number parsing
inline bool IsDigit(char c) { return static_cast<unsigned char>(c - '0') < 10; }
inline bool IsBlank(char c) { return c == ' ' || c == '\t'; }

constexpr double kPow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                             1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

// Parses a number starting at p (no leading blanks) and returns the end, or
// nullptr when there is no finite number there. Stops at the first character
// that cannot continue the number; the caller checks what follows.
// Every buffer handed to ParseNumber has this many readable bytes past the
// end of the text (the digit scanner loads 8 bytes at a time).
constexpr size_t kParsePadding = 64;

constexpr uint64_t kPow10Int[] = {1, 10, 100, 1000, 10000, 100000, 1000000, 10000000, 100000000};

// Number of leading ASCII digits in the 8 bytes of v (first byte lowest),
// without carries between bytes.
inline int LeadingDigits(uint64_t v) {
  const uint64_t hi = v & 0x8080808080808080ull;
  const uint64_t lo = v & 0x7F7F7F7F7F7F7F7Full;
  const uint64_t ge30 = lo + 0x5050505050505050ull;  // bit 7 set iff byte >= '0'
  const uint64_t ge3a = lo + 0x4646464646464646ull;  // bit 7 set iff byte > '9'
  const uint64_t nondigit = (~ge30 | ge3a | hi) & 0x8080808080808080ull;
  return nondigit ? __builtin_ctzll(nondigit) >> 3 : 8;
}

// Value of the first k (1..8) digit bytes of v. Bytes past k may borrow in
// the subtraction, but only upwards, and the shift drops them.
inline uint64_t DigitsValue(uint64_t v, int k) {
  v = (v - 0x3030303030303030ull) << (8 * (8 - k));
  v = ((v & 0x0F0F0F0F0F0F0F0Full) * 2561) >> 8;
  v = ((v & 0x00FF00FF00FF00FFull) * 6553601) >> 16;
  return ((v & 0x0000FFFF0000FFFFull) * 42949672960001ull) >> 32;
}

// Set bits of x (SWAR: __builtin_popcountll is a library call without
// -mpopcnt).
inline int BitCount(uint64_t x) {
  x -= (x >> 1) & 0x5555555555555555ull;
  x = (x & 0x3333333333333333ull) + ((x >> 2) & 0x3333333333333333ull);
  x = (x + (x >> 4)) & 0x0F0F0F0F0F0F0F0Full;
  return static_cast<int>((x * 0x0101010101010101ull) >> 56);
}

// DigitsValue for k = 1..4 in 32-bit lanes: one multiply step fewer (the
// counts, temperatures and times of typical logs have at most 4 digits on
// each side of the point).
inline uint32_t DigitsValue4(uint64_t v, int k) {
  uint32_t x = (static_cast<uint32_t>(v) - 0x30303030u) << (8 * (4 - k));
  x = ((x & 0x0F0F0F0Fu) * 2561u) >> 8;
  return ((x & 0x00FF00FFu) * 6553601u) >> 16;
}
inline uint64_t DigitsValueAny(uint64_t v, int k) {
  return k <= 4 ? DigitsValue4(v, k) : DigitsValue(v, k);
}

// Appends the run of digits at p (< end) to *m, 8 at a time. Returns the
// number of digits; *digits counts all appended so far and *exact turns false
// past 19 (the caller then uses from_chars).
[[gnu::always_inline]] inline const char* ScanDigits(const char* p, const char* end, uint64_t* m,
                                                     int* digits, bool* exact, int* count) {
  *count = 0;
  while (p < end) {
    uint64_t w;
    std::memcpy(&w, p, 8);
    int k = LeadingDigits(w);
    if (k > end - p) k = static_cast<int>(end - p);
    if (k == 0) break;
    if (*digits + k <= 19) {
      *m = *m * kPow10Int[k] + DigitsValue(w, k);
      *digits += k;
    } else {
      *exact = false;
    }
    p += k;
    *count += k;
    if (k < 8) break;
  }
  return p;
}

// Parses a number starting at p (no leading blanks) and returns the end, or
// nullptr when there is no finite number there. Stops at the first character
// that cannot continue the number; the caller checks what follows. Reads up
// to kParsePadding bytes past `end`.
[[gnu::always_inline]] inline const char* ParseNumber(const char* p, const char* end, double* out) {
  const char* const start = p;
  bool neg = false;
  if (p < end && (*p == '-' || *p == '+')) {
    neg = *p == '-';
    ++p;
  }
  uint64_t mantissa = 0;
  int digits = 0;  // digits in mantissa, leading zeros included
  int exp10 = 0;
  bool exact = true;
  int n_int = 0, n_frac = 0;
  p = ScanDigits(p, end, &mantissa, &digits, &exact, &n_int);
  if (p < end && *p == '.') {
    ++p;
    p = ScanDigits(p, end, &mantissa, &digits, &exact, &n_frac);
    exp10 = -n_frac;
  }
  if (n_int + n_frac == 0) return nullptr;
  if (p < end && (*p == 'e' || *p == 'E')) {
    const char* q = p + 1;
    bool eneg = false;
    if (q < end && (*q == '-' || *q == '+')) {
      eneg = *q == '-';
      ++q;
    }
    if (q < end && IsDigit(*q)) {
      int e = 0;
      while (q < end && IsDigit(*q)) {
        if (e < 100000) e = e * 10 + (*q - '0');
        ++q;
      }
      exp10 += eneg ? -e : e;
      p = q;
    }
    // "1e" or "1e+" : leave p at 'e'; the caller reports junk after the number.
  }
  if (exact && mantissa <= (uint64_t{1} << 53) && exp10 >= -22 && exp10 <= 22) {
    double v = static_cast<double>(mantissa);
    v = exp10 < 0 ? v / kPow10[-exp10] : v * kPow10[exp10];
    *out = neg ? -v : v;
    return p;
  }
  // General case: from_chars is correctly rounded like the fast path.
  const char* s = (*start == '+') ? start + 1 : start;
  double v = 0;
  const auto [ptr, ec] = std::from_chars(s, p, v);
  if (ec != std::errc() || ptr != p || !std::isfinite(v)) return nullptr;
  *out = v;
  return p;
}

const char* SkipBlanks(const char* p, const char* end) {
  while (p < end && IsBlank(*p)) ++p;
  return p;
}

std::string Printable(std::string_view s) {
  if (s.size() > 40) s = s.substr(0, 40);
  std::string out;
  for (char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if (u < 0x20 || u >= 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", u);
      out += buf;
    } else {
      out += c;
    }
  }
  return out;
}

bool HasBinaryByte(std::string_view s, unsigned char* which) {
  for (char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if ((u < 0x20 && u != '\t' && u != '\r') || u == 0x7f) {
      *which = u;
      return true;
    }
  }
  return false;
}

// ------------------------------------------------------------ byte sources
class ByteSource {
 public:
  virtual ~ByteSource() = default;
  // Reads up to n bytes; 0 at the end. Throws on failure.
  virtual size_t Read(char* dst, size_t n) = 0;
  virtual long long Consumed() const = 0;
  // A short Read is the end of the input, unless the source failed after
  // delivering data: then the next Read throws the error.
  virtual bool ErrorPending() const { return false; }
};

class FdSource : public ByteSource {
 public:
  FdSource(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  ~FdSource() override { ::close(fd_); }
  size_t Read(char* dst, size_t n) override {
    size_t got = 0;
    while (got < n) {
      const ssize_t r = ::read(fd_, dst + got, n - got);
      if (r < 0) {
        if (errno == EINTR) continue;
        ThrowIo(path_, std::string("read failed: ") + std::strerror(errno));
      }
      if (r == 0) break;
      got += static_cast<size_t>(r);
    }
    consumed_.fetch_add(static_cast<long long>(got), std::memory_order_relaxed);
    return got;
  }
  long long Consumed() const override { return consumed_.load(std::memory_order_relaxed); }

 private:
  int fd_;
  std::string path_;
  std::atomic<long long> consumed_{0};
};

class GzSource : public ByteSource {
 public:
  GzSource(int fd, std::string path) : path_(std::move(path)) {
    gz_ = gzdopen(fd, "rb");
    if (gz_ == nullptr) {
      ::close(fd);
      ThrowIo(path_, "cannot open gzip stream");
    }
    gzbuffer(gz_, kBuffer);
  }
  ~GzSource() override { gzclose(gz_); }
  // A damaged or truncated stream yields every byte zlib decompressed before
  // the damage, and the error on the next call: where the data ends (and so
  // which error the reader reports first) must not depend on the block size.
  // Requests of at most kBuffer bytes make zlib decompress through its own
  // buffer, whose fills depend on the stream only (larger requests are
  // decompressed in place, and a failure loses the whole request).
  size_t Read(char* dst, size_t n) override {
    if (failed_) Corrupt();
    size_t got = 0;
    while (got < n) {
      const unsigned want = static_cast<unsigned>(std::min<size_t>(n - got, kBuffer));
      const z_off_t before = gztell(gz_);
      const int r = gzread(gz_, dst + got, want);
      if (r > 0) {
        got += static_cast<size_t>(r);
        continue;
      }
      int err = Z_OK;
      gzerror(gz_, &err);
      if (r < 0 || err != Z_OK) {
        // gzread returns -1 without counting the bytes it copied before the
        // failing inflate; its position does count them.
        const z_off_t after = gztell(gz_);
        if (r < 0 && before >= 0 && after > before) got += static_cast<size_t>(after - before);
        failed_ = true;
      }
      break;
    }
    consumed_.store(gzoffset(gz_), std::memory_order_relaxed);
    if (failed_ && got == 0) Corrupt();
    return got;
  }
  long long Consumed() const override { return consumed_.load(std::memory_order_relaxed); }
  bool ErrorPending() const override { return failed_; }

 private:
  [[noreturn]] void Corrupt() {
    int err = Z_OK;
    const char* msg = gzerror(gz_, &err);
    ThrowInput(
        {path_, 0, 0},
        std::string("gzip data is damaged or truncated: ") + (msg ? msg : "unknown zlib error"),
        "the file was cut short or corrupted in transfer; copy it again or decompress it "
        "with gzip -t to check");
  }
  static constexpr unsigned kBuffer = 1u << 20;  // zlib's buffer size (gzbuffer)
  std::string path_;
  gzFile gz_ = nullptr;
  bool failed_ = false;  // the stream failed after delivering data; next Read throws
  std::atomic<long long> consumed_{0};
};

// ------------------------------------------------------------ parse plan
struct ParseError {
  bool set = false;
  uint32_t line = 0;  // 0-based within the block
  int column = 0;     // 1-based, 0 = n/a
  std::string message, hint;
};

// How the fast path stores a column.
struct FastColumn {
  enum Kind : uint8_t { kSkip, kDouble, kTime, kPose };
  Kind kind = kSkip;
  uint8_t offset = 0;  // kDouble: byte offset of the double in LogRow
};

struct ParsePlan {
  int ncols = 0;
  char delim = ',';  // 0: whitespace runs
  std::vector<int8_t> col_field;
  std::vector<FastColumn> fast;  // per column; empty: no fast path
  bool fast_all_mapped = false;  // no kSkip column
  std::vector<std::string> col_name;
  double time_scale = 1;
  size_t max_line = 1u << 20;
};

// Stores a fast-path field value into its place in the row; false for a pose
// id that is not an integer in -1..2e9 (the general path then reports it).
// `integral`: the field had no decimal point, so v is an integer (std::floor
// is a library call without SSE4.1).
inline bool StoreFastField(const FastColumn& fc, const ParsePlan& plan, double v, LogRow* row,
                           bool integral = false) {
  if (fc.kind == FastColumn::kDouble) {
    std::memcpy(reinterpret_cast<char*>(row) + fc.offset, &v, sizeof(double));
  } else if (fc.kind == FastColumn::kTime) {
    row->t = v * plan.time_scale;
  } else {  // kPose
    if ((!integral && v != std::floor(v)) || v < -1 || v > 2e9) return false;
    row->pose = static_cast<int32_t>(v);
  }
  return true;
}

// Byte column (1-based) of column `col` in a line.
int ColumnOffset(const ParsePlan& plan, std::string_view line, int col) {
  size_t i = 0;
  if (plan.delim == 0) {
    int c = -1;
    while (i < line.size()) {
      while (i < line.size() && IsBlank(line[i])) ++i;
      if (i >= line.size()) break;
      if (++c == col) return static_cast<int>(i) + 1;
      while (i < line.size() && !IsBlank(line[i])) ++i;
    }
    return static_cast<int>(line.size()) + 1;
  }
  for (int c = 0; c < col; ++c) {
    const size_t pos = line.find(plan.delim, i);
    if (pos == std::string_view::npos) return static_cast<int>(line.size()) + 1;
    i = pos + 1;
  }
  return static_cast<int>(i) + 1;
}

std::string ColumnLabel(const ParsePlan& plan, int col) {
  return "column " + std::to_string(col + 1) + " ('" + plan.col_name[col] + "')";
}

void SetError(ParseError* err, uint32_t line, int column, std::string message, std::string hint) {
  err->set = true;
  err->line = line;
  err->column = column;
  err->message = std::move(message);
  err->hint = std::move(hint);
}

void FieldError(const ParsePlan& plan, const char* line_start, const char* field_start,
                const char* line_end, int col, uint32_t line, ParseError* err) {
  const char* fe = field_start;
  if (plan.delim == 0) {
    while (fe < line_end && !IsBlank(*fe)) ++fe;
  } else {
    while (fe < line_end && *fe != plan.delim) ++fe;
  }
  const std::string_view text(field_start, static_cast<size_t>(fe - field_start));
  const std::string_view trimmed = Trim(text);
  unsigned char bad = 0;
  const int column = static_cast<int>(field_start - line_start) + 1;
  if (HasBinaryByte(text, &bad)) {
    char buf[8];
    std::snprintf(buf, sizeof(buf), "0x%02x", bad);
    SetError(err, line, column,
             "binary data (byte " + std::string(buf) + ") in " + ColumnLabel(plan, col) +
                 " where a number was expected",
             "this is not a text log here: the file is damaged, or compressed with something "
             "other than gzip");
  } else if (trimmed.empty()) {
    SetError(err, line, column, ColumnLabel(plan, col) + " is empty",
             "every row needs a number in every mapped column; fill or delete the row");
  } else {
    SetError(err, line, column,
             ColumnLabel(plan, col) + ": '" + Printable(trimmed) + "' is not a finite number",
             "write plain decimal numbers (e.g. -12.5 or 1.2e-3); NaN and Inf are not accepted");
  }
}

void FieldCountError(const ParsePlan& plan, const char* line_start, const char* line_end,
                     const char* at, int fields, uint32_t line, ParseError* err) {
  SetError(
      err, line, static_cast<int>(at - line_start) + 1,
      "row has " + std::to_string(fields) + " fields, the header has " + std::to_string(plan.ncols),
      fields < plan.ncols ? "the row is cut short; complete or delete it"
                          : "the row has extra fields; check the delimiter or delete the row");
  (void)line_end;
}

// Where a field's value goes in LogRow (index into a double view of the row).
inline double* Slot(int field, LogRow* row) {
  switch (field) {
    case 0:
      return &row->t;
    case 1:
      return &row->temp_c;
    case 9:
      return &row->chamber_c;
    default:
      return &row->v[static_cast<size_t>(field - 2)];
  }
}

inline void Store(int field, double value, LogRow* row) { *Slot(field, row) = value; }

// Parses the value of column `col` (mapped to `field`) in [p, e). Returns
// the end of the number or nullptr after setting *err.
inline bool StoreField(const ParsePlan& plan, int field, double value, const char* line_start,
                       const char* field_start, const char* e, int col, uint32_t line, LogRow* row,
                       ParseError* err) {
  if (field == static_cast<int>(Field::kPose)) {
    if (value != std::floor(value) || value < -1 || value > 2e9) {
      SetError(
          err, line, static_cast<int>(field_start - line_start) + 1,
          ColumnLabel(plan, col) + ": pose id must be an integer >= -1 (-1 = moving), not '" +
              Printable(Trim(std::string_view(field_start, static_cast<size_t>(e - field_start)))
                            .substr(0, 20)) +
              "'",
          "write the id of the pose plan row the fixture holds, or -1 while it moves");
      return false;
    }
    row->pose = static_cast<int32_t>(value);
    return true;
  }
  if (field == static_cast<int>(Field::kT) && plan.time_scale != 1) value *= plan.time_scale;
  Store(field, value, row);
  return true;
}

// ------------------------------------------------------------ fast path
// Most lines of a log are plain: every mapped field a decimal number
// [-]digits[.digits] (at most 7 integer and 7 fraction digits, no blanks, no
// exponent) and a '\n' (or "\r\n") at the end. FastNumber and FastLine
// parse those in one pass over the bytes, with the same results as
// ParseNumber (the mantissa has at most 14 digits, so the single rounding of
// mantissa / 10^k is the correctly rounded value). Anything else (blanks,
// comments, exponents, long numbers, errors) returns nullptr and the line
// goes through the general path, which also words the errors.

// Parses the number at q followed by `term`; returns the position of `term`
// or nullptr. Reads at most kParsePadding bytes past any byte it consumes;
// the text must be followed by kParsePadding bytes that are not digits.
[[gnu::always_inline]] inline const char* FastNumber(const char* q, char term, double* out) {
  const bool neg = *q == '-';
  q += neg;
  uint64_t w;
  std::memcpy(&w, q, 8);
  const int k = LeadingDigits(w);
  if (k == 0 || k == 8) return nullptr;
  uint64_t m = DigitsValue(w, k);
  q += k;
  double v;
  if (*q == '.') {
    ++q;
    std::memcpy(&w, q, 8);
    const int f = LeadingDigits(w);
    if (f == 0 || f == 8) return nullptr;
    m = m * kPow10Int[f] + DigitsValue(w, f);
    q += f;
    v = static_cast<double>(m) / kPow10[f];
  } else {
    v = static_cast<double>(m);
  }
  if (*q != term) return nullptr;
  *out = neg ? -v : v;
  return q;
}

// Parses the plain line at p (see above) into *row; returns the start of the
// next line, or nullptr when the line needs the general path. `end` is the
// end of the text.
[[gnu::always_inline]] inline const char* FastLine(const ParsePlan& plan, const char* p,
                                                   const char* end, LogRow* row) {
  const char* q = p;
  const int ncols = plan.ncols;
  const char delim = plan.delim;
  const FastColumn* cols = plan.fast.data();
  for (int c = 0; c < ncols; ++c) {
    const bool last = c + 1 == ncols;
    const char term = last ? '\n' : delim;
    const FastColumn fc = cols[c];
    if (fc.kind == FastColumn::kSkip) {
      while (q < end && *q != term && *q != '\n') ++q;
      if (q >= end || *q != term) return nullptr;
    } else {
      double v;
      const char* ne = FastNumber(q, term, &v);
      if (ne == nullptr) {
        if (!last) return nullptr;
        ne = FastNumber(q, '\r', &v);  // "\r\n" line ends
        if (ne == nullptr || ne[1] != '\n') return nullptr;
        ++ne;
      }
      q = ne;
      if (!StoreFastField(fc, plan, v, row)) return nullptr;
    }
    ++q;  // the delimiter or the line break
  }
  if (static_cast<size_t>(q - p) > plan.max_line) return nullptr;
  return q;
}

// Bits i set where p[i] == a (*ma) and where p[i] == b (*mb), for the 64
// bytes at p.
inline void ByteMasks(const char* p, char a, char b, uint64_t* ma, uint64_t* mb) {
#if defined(__SSE2__)
  const __m128i ka = _mm_set1_epi8(a), kb = _mm_set1_epi8(b);
  uint64_t x = 0, y = 0;
  for (int i = 0; i < 4; ++i) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 16 * i));
    x |= static_cast<uint64_t>(static_cast<uint32_t>(_mm_movemask_epi8(_mm_cmpeq_epi8(v, ka))))
         << (16 * i);
    y |= static_cast<uint64_t>(static_cast<uint32_t>(_mm_movemask_epi8(_mm_cmpeq_epi8(v, kb))))
         << (16 * i);
  }
  *ma = x;
  *mb = y;
#else
  uint64_t x = 0, y = 0;
  for (int i = 0; i < 64; ++i) {
    x |= static_cast<uint64_t>(p[i] == a) << i;
    y |= static_cast<uint64_t>(p[i] == b) << i;
  }
  *ma = x;
  *mb = y;
#endif
}

// Value of the plain decimal field [s, s + len) ([-]digits[.digits], at
// most 15 digits); false for anything else. The same value as ParseNumber.
[[gnu::always_inline]] inline bool FieldValue(const char* s, int len, double* out) {
  const bool neg = *s == '-';
  s += neg;
  len -= neg;
  if (len <= 0 || len > 16) return false;
  uint64_t w;
  std::memcpy(&w, s, 8);
  const int k = LeadingDigits(w);
  double v;
  if (k >= len) {
    v = static_cast<double>(DigitsValue(w, len));
  } else {
    if (k == 0 || s[k] != '.') return false;
    const int f = len - k - 1;
    if (f <= 0 || f > 7) return false;
    uint64_t w2;
    std::memcpy(&w2, s + k + 1, 8);
    if (LeadingDigits(w2) < f) return false;
    const uint64_t m = DigitsValue(w, k) * kPow10Int[f] + DigitsValue(w2, f);
    v = static_cast<double>(m) / kPow10[f];
  }
  *out = neg ? -v : v;
  return true;
}

// FastLine for a line of at most 63 bytes: the field boundaries come from
// byte masks of the 64 bytes at p, so the fields parse independently of
// each other. `limit` = bytes of text from p. nullptr: use FastLine.
[[gnu::always_inline]] inline const char* MaskLine(const ParsePlan& plan, const char* p,
                                                   size_t limit, LogRow* row) {
  uint64_t nl, delims;
  ByteMasks(p, '\n', plan.delim, &nl, &delims);
  if (limit < 64) nl &= (uint64_t{1} << limit) - 1;
  if (nl == 0) return nullptr;
  const int line_end = __builtin_ctzll(nl);
  if (static_cast<size_t>(line_end) > plan.max_line) return nullptr;
  const uint64_t upto = (uint64_t{2} << line_end) - 1;  // bits 0 .. line_end
  uint64_t seps = (delims & upto) | (uint64_t{1} << line_end);
  const int ncols = plan.ncols;
  const int cr = line_end > 0 && p[line_end - 1] == '\r';
  const FastColumn* cols = plan.fast.data();
  int start = 0;
  for (int c = 0; c < ncols; ++c) {
    if (seps == 0) return nullptr;  // too few fields
    int end = __builtin_ctzll(seps);
    seps &= seps - 1;
    const FastColumn fc = cols[c];
    if (fc.kind != FastColumn::kSkip) {
      if (c + 1 == ncols) end -= cr;
      double v;
      if (!FieldValue(p + start, end - start, &v)) return nullptr;
      if (!StoreFastField(fc, plan, v, row)) return nullptr;
    }
    start = end + 1;
  }
  if (seps != 0) return nullptr;  // too many fields
  return p + line_end + 1;
}

// Where the 64 bytes at p hold a line break, the delimiter, an ASCII
// digit, '.' and '-' (bit i for p[i]).
struct LineMasks {
  uint64_t nl = 0, delim = 0, digit = 0, dot = 0, minus = 0;
};
// The byte constants of MasksAt, built once per block: built per line from
// plan.delim (which the row stores may alias, so it is reloaded), the
// broadcast went through a byte store and a wider load that cannot be
// forwarded, a stall on every line.
struct MaskConsts {
#if defined(__SSE2__)
  __m128i nl, delim, dot, minus, zero, nine;
#endif
  char delim_char = ',';
  explicit MaskConsts(char d) : delim_char(d) {
#if defined(__SSE2__)
    nl = _mm_set1_epi8('\n');
    delim = _mm_set1_epi8(d);
    dot = _mm_set1_epi8('.');
    minus = _mm_set1_epi8('-');
    zero = _mm_set1_epi8('0');
    nine = _mm_set1_epi8(9);
#endif
  }
};
[[gnu::always_inline]] inline void MasksAt(const char* p, const MaskConsts& k, LineMasks* m) {
#if defined(__SSE2__)
  const auto bits = [](__m128i x, int i) {
    return static_cast<uint64_t>(static_cast<uint32_t>(_mm_movemask_epi8(x))) << (16 * i);
  };
  for (int i = 0; i < 4; ++i) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 16 * i));
    const __m128i d = _mm_sub_epi8(v, k.zero);
    m->nl |= bits(_mm_cmpeq_epi8(v, k.nl), i);
    m->delim |= bits(_mm_cmpeq_epi8(v, k.delim), i);
    m->dot |= bits(_mm_cmpeq_epi8(v, k.dot), i);
    m->minus |= bits(_mm_cmpeq_epi8(v, k.minus), i);
    m->digit |= bits(_mm_cmpeq_epi8(_mm_min_epu8(d, k.nine), d), i);  // d <= 9 unsigned
  }
#else
  for (int i = 0; i < 64; ++i) {
    const uint64_t b = uint64_t{1} << i;
    m->nl |= p[i] == '\n' ? b : 0;
    m->delim |= p[i] == k.delim_char ? b : 0;
    m->dot |= p[i] == '.' ? b : 0;
    m->minus |= p[i] == '-' ? b : 0;
    m->digit |= IsDigit(p[i]) ? b : 0;
  }
#endif
}

// MaskLine for layouts whose every column is mapped: the syntax of all
// fields ([-]digits[.digits]) is checked on the masks of the whole line at
// once, so each field only converts its digits. The same values as
// FieldValue. nullptr: use the other paths.
[[gnu::always_inline]] inline const char* MaskLineAllMapped(const ParsePlan& plan,
                                                            const MaskConsts& consts, const char* p,
                                                            size_t limit, LogRow* row) {
  LineMasks m;
  MasksAt(p, consts, &m);
  uint64_t nl = m.nl;
  if (limit < 64) nl &= (uint64_t{1} << limit) - 1;
  if (nl == 0) return nullptr;
  const int line_end = __builtin_ctzll(nl);
  if (static_cast<size_t>(line_end) > plan.max_line) return nullptr;
  const int content_end = line_end - (line_end > 0 && p[line_end - 1] == '\r');
  const uint64_t content = (uint64_t{1} << content_end) - 1;
  const uint64_t digit = m.digit & content, minus = m.minus & content, dot = m.dot & content;
  const uint64_t delims = m.delim & content;
  const uint64_t starts = (delims << 1) | 1;                       // first byte of each field
  if (((digit | dot | minus | delims) & content) != content ||     // other bytes
      (minus & ~starts) != 0 ||                                    // '-' inside a field
      ((minus << 1) & ~digit) != 0 ||                              // '-' without digits
      (starts & ~minus & ~digit) != 0 ||                           // empty field, '.5'
      (dot & ~(digit << 1)) != 0 || (dot & ~(digit >> 1)) != 0) {  // '1.', '.' alone
    return nullptr;
  }
  uint64_t seps = delims | (uint64_t{1} << content_end);
  const FastColumn* cols = plan.fast.data();
  const int ncols = plan.ncols;
  if (BitCount(seps) != ncols) return nullptr;  // too few or too many fields
  int start = 0;
  for (int c = 0; c < ncols; ++c) {
    const int end = __builtin_ctzll(seps);
    seps &= seps - 1;
    const int neg = static_cast<int>((minus >> start) & 1);
    const int ds = start + neg;
    const uint64_t fdot = dot & ((uint64_t{1} << end) - 1) & ~((uint64_t{1} << start) - 1);
    uint64_t w;
    std::memcpy(&w, p + ds, 8);
    double v;
    if (fdot == 0) {
      const int len = end - ds;
      if (len > 8) return nullptr;
      v = static_cast<double>(DigitsValueAny(w, len));
    } else {
      if ((fdot & (fdot - 1)) != 0) return nullptr;  // two dots
      const int dp = __builtin_ctzll(fdot);
      const int k = dp - ds, f = end - dp - 1;
      if (k > 8 || f > 7) return nullptr;
      uint64_t w2;
      std::memcpy(&w2, p + dp + 1, 8);
      const uint64_t mant = DigitsValueAny(w, k) * kPow10Int[f] + DigitsValueAny(w2, f);
      v = static_cast<double>(mant) / kPow10[f];
    }
    if (neg) v = -v;
    const FastColumn fc = cols[c];
    if (!StoreFastField(fc, plan, v, row, fdot == 0)) return nullptr;
    start = end + 1;
  }
  return p + line_end + 1;
}

// Parses a whole block into rows. Stops at the first error.
void ParseBlock(const ParsePlan& plan, std::string_view text, RowBatch* out, uint32_t* lines,
                ParseError* err) {
  out->rows.clear();
  const char* p = text.data();
  const char* const end = p + text.size();
  uint32_t line = 0;
  const char delim = plan.delim;
  const int ncols = plan.ncols;
  const int8_t* col_field = plan.col_field.data();
  const bool fast = !plan.fast.empty();
  const MaskConsts consts(plan.delim);
  // Copied into each new row: cheaper than value-initialising it (which
  // compiles to a rep stos with its start-up cost on every row).
  const LogRow blank{};
  while (p < end) {
    if (fast) {
      LogRow& row = out->rows.emplace_back(blank);
      const size_t limit = static_cast<size_t>(end - p);
      const char* next = plan.fast_all_mapped ? MaskLineAllMapped(plan, consts, p, limit, &row)
                                              : MaskLine(plan, p, limit, &row);
      if (next == nullptr) {
        row = LogRow{};
        next = FastLine(plan, p, end, &row);
      }
      if (next != nullptr) {
        row.line_in_block = line;
        row.offset = static_cast<uint32_t>(p - text.data());
        ++line;
        p = next;
        continue;
      }
      out->rows.pop_back();
    }
    const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
    const char* le = nl ? nl : end;
    const char* next = nl ? nl + 1 : end;
    if (static_cast<size_t>(le - p) > plan.max_line) {
      SetError(err, line, 1, "line is longer than " + std::to_string(plan.max_line) + " bytes",
               "this is not a line-oriented text log (binary data or missing line breaks)");
      *lines = line;
      return;
    }
    const char* e = le;
    if (e > p && e[-1] == '\r') --e;
    const char* q = SkipBlanks(p, e);
    if (q == e || *q == '#') {  // blank line or comment
      ++line;
      p = next;
      continue;
    }
    LogRow& row = out->rows.emplace_back();
    row.line_in_block = line;
    row.offset = static_cast<uint32_t>(p - text.data());
    bool ok = true;
    if (delim != 0) {
      q = p;
      for (int c = 0; c < ncols; ++c) {
        const int f = col_field[c];
        const char* field_start = q;
        if (f >= 0) {
          q = SkipBlanks(q, e);
          double value;
          const char* ne = ParseNumber(q, e, &value);
          if (ne == nullptr) {
            if (q == e && c + 1 < ncols) {
              FieldCountError(plan, p, e, e, c + 1, line, err);
            } else {
              FieldError(plan, p, field_start, e, c, line, err);
            }
            ok = false;
            break;
          }
          q = SkipBlanks(ne, e);
          if (q < e && *q != delim) {
            FieldError(plan, p, field_start, e, c, line, err);
            ok = false;
            break;
          }
          if (!StoreField(plan, f, value, p, field_start, q, c, line, &row, err)) {
            ok = false;
            break;
          }
        } else {
          const void* d = std::memchr(q, delim, static_cast<size_t>(e - q));
          q = d ? static_cast<const char*>(d) : e;
        }
        if (c + 1 < ncols) {
          if (q < e) {
            ++q;  // the delimiter
          } else {
            FieldCountError(plan, p, e, e, c + 1, line, err);
            ok = false;
            break;
          }
        } else if (q < e) {
          int fields = ncols;
          for (const char* r = q; r < e; ++r) fields += (*r == delim);
          FieldCountError(plan, p, e, q, fields, line, err);
          ok = false;
        }
      }
    } else {
      q = SkipBlanks(p, e);
      for (int c = 0; c < ncols; ++c) {
        if (q >= e) {
          FieldCountError(plan, p, e, e, c, line, err);
          ok = false;
          break;
        }
        const char* te = q;
        while (te < e && !IsBlank(*te)) ++te;
        const int f = col_field[c];
        if (f >= 0) {
          double value;
          const char* ne = ParseNumber(q, te, &value);
          if (ne != te) {
            FieldError(plan, p, q, e, c, line, err);
            ok = false;
            break;
          }
          if (!StoreField(plan, f, value, p, q, te, c, line, &row, err)) {
            ok = false;
            break;
          }
        }
        q = SkipBlanks(te, e);
      }
      if (ok && q < e) {
        int fields = ncols;
        const char* r = q;
        while (r < e) {
          ++fields;
          while (r < e && !IsBlank(*r)) ++r;
          r = SkipBlanks(r, e);
        }
        FieldCountError(plan, p, e, q, fields, line, err);
        ok = false;
      }
    }
    if (!ok) {
      out->rows.pop_back();
      *lines = line;
      return;
    }
    ++line;
    p = next;
  }
  *lines = line;
}

// Growable byte buffer that, unlike std::string::resize, does not clear
// what it exposes (the bytes are read into it right away).
class TextBuffer {
 public:
  char* data() { return data_.get(); }
  size_t size() const { return size_; }
  void Clear() { size_ = 0; }
  void Reserve(size_t n) {
    if (n <= cap_) return;
    const size_t cap = std::max(n, cap_ + cap_ / 2);
    std::unique_ptr<char[]> d(new char[cap + kParsePadding]());
    if (size_ > 0) std::memcpy(d.get(), data_.get(), size_);
    data_ = std::move(d);
    cap_ = cap;
  }
  void SetSize(size_t n) { size_ = n; }  // n <= capacity
  void Append(const char* p, size_t n) {
    Reserve(size_ + n);
    if (n > 0) std::memcpy(data_.get() + size_, p, n);
    size_ += n;
  }
  std::string_view view() const { return {data_.get(), size_}; }

 private:
  std::unique_ptr<char[]> data_;
  size_t size_ = 0, cap_ = 0;
};

// A block on its way through the pipeline.
struct Work {
  TextBuffer buf;
  RowBatch batch;
  uint32_t lines = 0;
  ParseError error;
  std::exception_ptr exception;  // failure while reading
  bool end = false;              // no more blocks
};

}  // namespace

// ------------------------------------------------------------ implementation
struct LogReader::Impl {
  LogReaderOptions options;
  ParsePlan plan;
  std::string path;
  std::unique_ptr<ByteSource> source;
  std::string carry;
  bool source_eof = false;
  long long next_seq_to_read = 0;

  // Consumer state.
  long long next_seq = 0;
  long long next_line = 1;
  std::unique_ptr<Work> current;
  std::exception_ptr pending;
  bool finished = false;

  // Threads.
  bool threaded = false;
  size_t max_in_flight = 4;
  std::thread reader;
  std::vector<std::thread> workers;
  std::mutex mu;
  std::condition_variable cv_read, cv_work, cv_done;
  std::deque<std::unique_ptr<Work>> to_parse;
  std::map<long long, std::unique_ptr<Work>> parsed;
  std::vector<std::unique_ptr<Work>> spare;
  size_t in_flight = 0;
  bool stop = false;

  ~Impl() {
    {
      std::lock_guard<std::mutex> lock(mu);
      stop = true;
    }
    cv_read.notify_all();
    cv_work.notify_all();
    cv_done.notify_all();
    if (reader.joinable()) reader.join();
    for (auto& w : workers) w.join();
  }

  // Reads the next block (cut at the last newline) into *w. Sets w->end at the
  // end of input. Throws on read failure.
  void ReadBlock(Work* w) {
    TextBuffer& buf = w->buf;
    buf.Clear();
    buf.Append(carry.data(), carry.size());
    carry.clear();
    const size_t want = options.block_bytes;
    auto read_more = [&](size_t n) {
      buf.Reserve(buf.size() + n);
      const size_t got = source->Read(buf.data() + buf.size(), n);
      buf.SetSize(buf.size() + got);
      if (got < n && !source->ErrorPending()) source_eof = true;
    };
    // After a failure of the source, the lines carried over are parsed before
    // the next read throws the error (block size independent).
    const bool hold = source->ErrorPending() && buf.size() > 0;
    if (!source_eof && !hold && buf.size() < want) read_more(want - buf.size());
    while (true) {
      if (buf.size() == 0) {
        w->end = true;
        return;
      }
      const char* d = buf.data();
      const void* nl = ::memrchr(d, '\n', buf.size());
      if (nl != nullptr) {
        const size_t last = static_cast<size_t>(static_cast<const char*>(nl) - d);
        carry.assign(d + last + 1, buf.size() - last - 1);
        buf.SetSize(last + 1);
        break;
      }
      if (source_eof) break;  // final line without a line break
      if (buf.size() > options.max_line_bytes) {
        buf.Clear();
        SetError(&w->error, 0, 1,
                 "line is longer than " + std::to_string(options.max_line_bytes) + " bytes",
                 "this is not a line-oriented text log (binary data or missing line breaks)");
        source_eof = true;
        break;
      }
      read_more(want);  // a line longer than the block: read on
    }
    // The fast path needs non-digit bytes after the text.
    if (buf.data() != nullptr) std::memset(buf.data() + buf.size(), 0, kParsePadding);
    w->batch.text = buf.view();
  }

  void Parse(Work* w) {
    if (w->end || w->error.set) return;
    w->batch.rows.reserve(w->batch.text.size() / 24 + 16);
    ParseBlock(plan, w->batch.text, &w->batch, &w->lines, &w->error);
  }

  std::unique_ptr<Work> TakeSpare() {
    if (!spare.empty()) {
      auto w = std::move(spare.back());
      spare.pop_back();
      w->batch.rows.clear();
      w->batch.text = {};
      w->buf.Clear();
      w->lines = 0;
      w->error = ParseError{};
      w->exception = nullptr;
      w->end = false;
      return w;
    }
    return std::make_unique<Work>();
  }

  void ReaderLoop() {
    while (true) {
      std::unique_ptr<Work> w;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv_read.wait(lock, [&] { return stop || in_flight < max_in_flight; });
        if (stop) return;
        ++in_flight;
        w = TakeSpare();
      }
      w->batch.seq = next_seq_to_read++;
      try {
        ReadBlock(w.get());
      } catch (...) {
        w->exception = std::current_exception();
        w->end = true;
      }
      const bool last = w->end || w->error.set;
      {
        std::lock_guard<std::mutex> lock(mu);
        if (w->end || w->error.set) {
          parsed[w->batch.seq] = std::move(w);
          cv_done.notify_all();
        } else {
          to_parse.push_back(std::move(w));
          cv_work.notify_one();
        }
      }
      if (last) return;
    }
  }

  void WorkerLoop() {
    while (true) {
      std::unique_ptr<Work> w;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv_work.wait(lock, [&] { return stop || !to_parse.empty(); });
        if (stop) return;
        w = std::move(to_parse.front());
        to_parse.pop_front();
      }
      try {
        Parse(w.get());
      } catch (...) {
        w->exception = std::current_exception();
      }
      {
        std::lock_guard<std::mutex> lock(mu);
        parsed[w->batch.seq] = std::move(w);
      }
      cv_done.notify_all();
    }
  }

  void Start(int threads) {
    threaded = threads > 1;
    if (!threaded) return;
    max_in_flight = static_cast<size_t>(threads + 2);
    reader = std::thread([this] { ReaderLoop(); });
    for (int i = 0; i < threads; ++i) workers.emplace_back([this] { WorkerLoop(); });
  }

  std::unique_ptr<Work> NextWork() {
    if (!threaded) {
      auto w = TakeSpare();
      w->batch.seq = next_seq_to_read++;
      try {
        ReadBlock(w.get());
      } catch (...) {
        w->exception = std::current_exception();
        w->end = true;
      }
      Parse(w.get());
      return w;
    }
    std::unique_lock<std::mutex> lock(mu);
    cv_done.wait(lock, [&] { return parsed.count(next_seq) > 0; });
    auto it = parsed.find(next_seq);
    auto w = std::move(it->second);
    parsed.erase(it);
    return w;
  }

  void Recycle(std::unique_ptr<Work> w) {
    if (!w) return;
    if (!threaded) {
      spare.push_back(std::move(w));
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      spare.push_back(std::move(w));
      --in_flight;
    }
    cv_read.notify_one();
  }
};

namespace {

std::unique_ptr<ByteSource> OpenSource(const std::string& path, std::string* first,
                                       size_t first_bytes, bool* gzip, long long* file_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    ThrowIo(path, std::string("cannot open log: ") + std::strerror(errno),
            "check the path and permissions");
  }
  struct stat st {};
  if (::fstat(fd, &st) == 0) {
    if (S_ISDIR(st.st_mode)) {
      ::close(fd);
      ThrowIo(path, "is a folder, not a log file", "pass the log files inside it");
    }
    *file_bytes = static_cast<long long>(st.st_size);
  }
#ifdef POSIX_FADV_SEQUENTIAL
  ::posix_fadvise(fd, 0, 0, POSIX_FADV_SEQUENTIAL);
#endif
  auto plain = std::make_unique<FdSource>(fd, path);
  first->resize(first_bytes);
  first->resize(plain->Read(first->data(), first_bytes));
  const auto byte = [&](size_t i) {
    return i < first->size() ? static_cast<unsigned char>((*first)[i]) : 0u;
  };
  *gzip = byte(0) == 0x1f && byte(1) == 0x8b;
  if (*gzip) {
    const int fd2 = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd2 < 0) ThrowIo(path, std::string("cannot reopen log: ") + std::strerror(errno));
    plain.reset();
    auto gz = std::make_unique<GzSource>(fd2, path);
    first->resize(first_bytes);
    first->resize(gz->Read(first->data(), first_bytes));
    return gz;
  }
  const char* other = nullptr;
  if (byte(0) == 0x28 && byte(1) == 0xb5 && byte(2) == 0x2f && byte(3) == 0xfd) other = "zstd";
  if (byte(0) == 0xfd && byte(1) == '7' && byte(2) == 'z' && byte(3) == 'X') other = "xz";
  if (byte(0) == 'B' && byte(1) == 'Z' && byte(2) == 'h') other = "bzip2";
  if (byte(0) == 'P' && byte(1) == 'K' && byte(2) == 3 && byte(3) == 4) other = "zip";
  if (other != nullptr) {
    ThrowInput({path, 0, 0}, std::string("log is compressed with ") + other + ", which is not read",
               "decompress it first, or recompress it with gzip (read directly)");
  }
  return plain;
}

bool ParseMetadataLine(std::string_view line, std::string* key, std::string* value) {
  // "# key: value"
  line.remove_prefix(1);
  const size_t colon = line.find(':');
  if (colon == std::string_view::npos) return false;
  const std::string_view k = Trim(line.substr(0, colon));
  if (k.empty()) return false;
  for (char c : k) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) {
      return false;
    }
  }
  *key = std::string(k);
  *value = std::string(Trim(line.substr(colon + 1)));
  return true;
}

std::vector<std::string> SplitHeader(std::string_view line, char delim) {
  std::vector<std::string> out;
  if (delim == 0) {
    size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && IsBlank(line[i])) ++i;
      if (i >= line.size()) break;
      const size_t s = i;
      while (i < line.size() && !IsBlank(line[i])) ++i;
      out.emplace_back(line.substr(s, i - s));
    }
    return out;
  }
  for (std::string_view f : SplitFields(line, delim)) out.emplace_back(Trim(f));
  return out;
}

}  // namespace

LogReader::LogReader(const std::string& path, const LogReaderOptions& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& im = *impl_;
  im.options = options;
  im.path = path;
  header_.path = path;
  if (options.block_bytes < 4096) {
    throw Error(ErrorKind::kUsage, "block size below 4096 bytes", "use a larger block size");
  }
  std::string text;
  im.source = OpenSource(path, &text, options.block_bytes, &header_.gzip, &header_.file_bytes);
  if (text.size() < options.block_bytes && !im.source->ErrorPending()) im.source_eof = true;
  const ColumnMapping& map = options.mapping;
  im.plan.delim = map.delimiter == ' ' ? 0 : map.delimiter;
  im.plan.time_scale = map.time_scale;
  im.plan.max_line = options.max_line_bytes;

  if (text.empty()) {
    ThrowInput({path, 0, 0}, "log file is empty", "the logger wrote nothing; check the recording");
  }
  // Header phase: metadata and comment lines, blank lines, then the header
  // row (or the first data row without a header).
  size_t pos = 0;
  long long line_no = 0;
  bool bom = text.size() >= 3 && StripBom(text).size() == text.size() - 3;
  if (bom) pos = 3;
  bool found = false;
  std::string_view header_line;
  while (!found) {
    size_t nl = text.find('\n', pos);
    if (nl == std::string::npos && !im.source_eof) {
      if (text.size() - pos > options.max_line_bytes) {
        ThrowInput({path, line_no + 1, 1},
                   "line is longer than " + std::to_string(options.max_line_bytes) + " bytes",
                   "this is not a line-oriented text log (binary data or missing line breaks)");
      }
      const size_t old = text.size();
      text.resize(old + options.block_bytes);
      const size_t got = im.source->Read(text.data() + old, options.block_bytes);
      text.resize(old + got);
      if (got < options.block_bytes && !im.source->ErrorPending()) im.source_eof = true;
      continue;
    }
    if (nl == std::string::npos) nl = text.size();
    if (pos >= text.size()) break;
    ++line_no;
    std::string_view raw(text.data() + pos, nl - pos);
    if (raw.size() > options.max_line_bytes) {
      ThrowInput({path, line_no, 1},
                 "line is longer than " + std::to_string(options.max_line_bytes) + " bytes",
                 "this is not a line-oriented text log (binary data or missing line breaks)");
    }
    unsigned char bad = 0;
    if (HasBinaryByte(raw, &bad)) {
      const size_t at = raw.find(static_cast<char>(bad));
      char buf[8];
      std::snprintf(buf, sizeof(buf), "0x%02x", bad);
      ThrowInput({path, line_no, static_cast<int>(at) + 1},
                 std::string("binary data (byte ") + buf + "): not a text log",
                 "pass a CSV/text log (gzip-compressed is fine)");
    }
    const std::string_view line = Trim(raw);
    if (line.empty()) {
      pos = nl + 1;
      continue;
    }
    if (line.front() == '#') {
      std::string k, v;
      if (ParseMetadataLine(line, &k, &v)) header_.metadata.emplace(k, v);
      pos = nl + 1;
      continue;
    }
    header_line = line;
    found = true;
    if (map.header) {
      header_.header_line = line_no;
      pos = nl + 1;
    } else {
      --line_no;  // the data starts here
    }
  }
  if (!found) {
    ThrowInput({path, line_no, 0},
               map.header ? "log has no header row (only metadata, comments or blank lines)"
                          : "log has no data rows",
               map.header ? "the first line that is not a '# key: value' line must be the "
                            "header t,temp_c,ax,ay,az,gx,gy,gz[,pose][,chamber_c]"
                          : "check that this is the right file");
  }
  // Columns.
  std::vector<std::string> names = SplitHeader(header_line, im.plan.delim);
  if (!map.header) {
    for (size_t i = 0; i < names.size(); ++i) names[i] = "#" + std::to_string(i + 1);
  } else {
    for (size_t i = 0; i < names.size(); ++i) {
      if (names[i].empty()) {
        ThrowInput({path, line_no, ColumnOffset(im.plan, header_line, static_cast<int>(i))},
                   "header column " + std::to_string(i + 1) + " has no name",
                   "name every column, e.g. t,temp_c,ax,ay,az,gx,gy,gz,pose");
      }
      for (size_t j = 0; j < i; ++j) {
        if (names[j] == names[i]) {
          ThrowInput({path, line_no, ColumnOffset(im.plan, header_line, static_cast<int>(i))},
                     "header names column '" + names[i] + "' twice",
                     "give every column its own name");
        }
      }
    }
  }
  header_.columns = names;
  im.plan.ncols = static_cast<int>(names.size());
  im.plan.col_name = names;
  im.plan.col_field.assign(names.size(), -1);
  std::string all;
  for (const auto& n : names) all += (all.empty() ? "" : ",") + n;
  for (int f = 0; f < kNumFields; ++f) {
    const Field field = FieldAt(f);
    const std::string& src = map.source[f];
    int col = -1;
    const bool optional_field = field == Field::kPose || field == Field::kChamberC ||
                                (field == Field::kT && map.rate_hz > 0);
    if (src == "-") {
      col = -1;
    } else if (!src.empty() && src[0] == '#') {
      long long n = 0;
      if (!ParseInt(std::string_view(src).substr(1), &n) || n < 1) {
        throw Error(ErrorKind::kUsage,
                    "column index '" + src + "' for " + FieldName(field) + " is not #N (N >= 1)",
                    "give columns as #1, #2, ...");
      }
      if (n > static_cast<long long>(names.size())) {
        ThrowInput({path, line_no + (map.header ? 0 : 1), 0},
                   std::string("column ") + src + " for '" + FieldName(field) +
                       "' does not exist: the file has " + std::to_string(names.size()) +
                       " columns",
                   "check the column mapping");
      }
      col = static_cast<int>(n - 1);
    } else if (!map.header) {
      if (!src.empty()) {
        throw Error(ErrorKind::kUsage,
                    std::string("column '") + src + "' for " + FieldName(field) +
                        " is a name, but the layout has no header",
                    "give columns as #N for a headerless layout");
      }
      col = -1;  // headerless default: absent
    } else {
      const std::string want = src.empty() ? FieldName(field) : src;
      const auto it = std::find(names.begin(), names.end(), want);
      if (it != names.end()) {
        col = static_cast<int>(it - names.begin());
      } else if (!src.empty() || !optional_field) {
        ThrowInput({path, line_no, 1},
                   std::string("missing required column '") + want + "'" +
                       (src.empty() ? "" : std::string(" (for ") + FieldName(field) + ")") +
                       "; the header has: " + all,
                   src.empty() && field == Field::kT
                       ? "add the time column, or give --rate-hz for a log without time"
                       : "rename the column in the header, or map it with --column " +
                             std::string(FieldName(field)) + "=NAME (or =- when absent)");
      }
    }
    if (col >= 0) {
      if (im.plan.col_field[col] >= 0) {
        throw Error(ErrorKind::kUsage,
                    std::string("column '") + names[col] + "' is mapped to both " +
                        FieldName(FieldAt(im.plan.col_field[col])) + " and " + FieldName(field),
                    "map every field to its own column");
      }
      im.plan.col_field[col] = static_cast<int8_t>(f);
    }
    header_.column_of[f] = col;
  }
  if (im.plan.delim != 0 && im.plan.delim != '\n' && im.plan.delim != '-' && im.plan.delim != '.' &&
      !IsDigit(im.plan.delim)) {
    im.plan.fast.resize(names.size());
    im.plan.fast_all_mapped = true;
    for (size_t c = 0; c < names.size(); ++c) {
      FastColumn& fc = im.plan.fast[c];
      const int f = im.plan.col_field[c];
      if (f < 0) {
        fc.kind = FastColumn::kSkip;
        im.plan.fast_all_mapped = false;
      } else if (f == static_cast<int>(Field::kPose)) {
        fc.kind = FastColumn::kPose;
      } else if (f == static_cast<int>(Field::kT) && im.plan.time_scale != 1) {
        fc.kind = FastColumn::kTime;
      } else {
        LogRow probe;
        fc.kind = FastColumn::kDouble;
        fc.offset = static_cast<uint8_t>(reinterpret_cast<const char*>(Slot(f, &probe)) -
                                         reinterpret_cast<const char*>(&probe));
      }
    }
  }
  if (!header_.Has(Field::kT) && !(map.rate_hz > 0)) {
    throw Error(ErrorKind::kUsage, std::string("no time column mapped in ") + path,
                "map the time column, or give a sample rate for a log without time");
  }
  im.next_line = line_no + 1;
  im.carry.assign(text, std::min(pos, text.size()), std::string::npos);
  int threads = options.threads;
  if (threads <= 0) {
    threads = static_cast<int>(std::min(4u, std::max(1u, std::thread::hardware_concurrency())));
  }
  // Small files: a single thread is fastest and avoids thread start-up.
  if (im.source_eof && im.carry.size() < options.block_bytes) threads = 1;
  im.Start(threads);
}

LogReader::~LogReader() = default;

long long LogReader::BytesConsumed() const { return impl_->source->Consumed(); }

SourceLocation LogReader::Where(const RowBatch& batch, const LogRow& row, Field field) const {
  const Impl& im = *impl_;
  std::string_view line = batch.text.substr(row.offset);
  const size_t nl = line.find('\n');
  if (nl != std::string_view::npos) line = line.substr(0, nl);
  int column = 0;
  const int col = header_.column_of[static_cast<int>(field)];
  if (col >= 0) column = ColumnOffset(im.plan, line, col);
  return {header_.path, batch.first_line + row.line_in_block, column};
}

void LogReader::ThrowAt(const RowBatch& batch, const LogRow& row, Field field,
                        const std::string& message, const std::string& hint) const {
  ThrowInput(Where(batch, row, field), message, hint);
}

const RowBatch* LogReader::Next() {
  Impl& im = *impl_;
  if (im.pending) std::rethrow_exception(im.pending);
  if (im.current) im.Recycle(std::move(im.current));
  if (im.finished) return nullptr;
  std::unique_ptr<Work> w = im.NextWork();
  ++im.next_seq;
  if (w->exception) {
    im.finished = true;
    im.pending = w->exception;
    std::rethrow_exception(w->exception);
  }
  w->batch.first_line = im.next_line;
  im.next_line += w->lines;
  if (w->error.set) {
    im.finished = true;
    const ParseError& e = w->error;
    im.pending = std::make_exception_ptr(
        Error(ErrorKind::kInput, e.message, e.hint,
              SourceLocation{header_.path, w->batch.first_line + e.line, e.column}));
    if (w->batch.rows.empty()) std::rethrow_exception(im.pending);
  } else if (w->end) {
    im.finished = true;
    im.Recycle(std::move(w));
    if (rows_returned_ == 0) {
      ThrowInput(
          {header_.path, im.next_line - 1, 0},
          header_.header_line > 0 ? "log has a header but no data rows" : "log has no data rows",
          "the recording stopped before the first sample; check the logger");
    }
    return nullptr;
  }
  const double rate = im.options.mapping.rate_hz;
  if (!header_.Has(Field::kT) && rate > 0) {
    long long i = rows_returned_;
    for (LogRow& r : w->batch.rows) r.t = static_cast<double>(i++) / rate;
  }
  rows_returned_ += static_cast<long long>(w->batch.rows.size());
  im.current = std::move(w);
  return &im.current->batch;
}

bool ParseNumberExact(std::string_view field, double* out) {
  std::string padded(field);
  padded.append(kParsePadding, '\0');
  const char* p = padded.data();
  const char* e = p + field.size();
  p = SkipBlanks(p, e);
  while (e > p && (IsBlank(e[-1]) || e[-1] == '\r')) --e;
  if (p == e) return false;
  const char* ne = ParseNumber(p, e, out);
  return ne == e;
}

}  // namespace chambercal::ingest
