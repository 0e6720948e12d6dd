// The line parser of the log reader: numbers, the per-line fast paths, the
// general path with its error messages, and ParseBlock (see parse_block.h).
#include "ingest/parse_block.h"

#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <cstring>

#include "core/text_util.h"

#if defined(__SSE2__)
#include <emmintrin.h>  // the byte masks and the streaming stores of RowStage
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>  // Avx512Masks
#define CHAMBERCAL_AVX512_PARSER 1
// The instructions of ParseBlockAvx512 and of all it inlines.
#define CHAMBERCAL_AVX512_TARGET \
  "avx512f,avx512bw,avx512vl,avx512dq,avx512vbmi,avx512vbmi2,avx2,bmi,bmi2,lzcnt,popcnt,fma"
#else
#define CHAMBERCAL_AVX512_PARSER 0
#endif

namespace chambercal::ingest {

// The digit arithmetic reads 8 bytes as a word, first byte lowest.
static_assert(std::endian::native == std::endian::little, "a little-endian CPU");
// The all-mapped fast path stores a pose id first as a double over the
// bytes of LogRow::pose and LogRow::line_in_block (set after the line).
static_assert(offsetof(LogRow, line_in_block) == offsetof(LogRow, pose) + 4 &&
                  offsetof(LogRow, pose) + sizeof(double) <= sizeof(LogRow),
              "LogRow layout");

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

void SetError(ParseError* err, uint32_t line, int column, BadLineReason reason, std::string message,
              std::string hint) {
  err->set = true;
  err->line = line;
  err->column = column;
  err->reason = reason;
  err->message = std::move(message);
  err->hint = std::move(hint);
}

namespace {

// ------------------------------------------------------------ number parsing

constexpr double kPow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                             1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

// The factors and divisors that give a field its sign without a branch
// (the signs of a column vary from line to line): x * -1 and x / -10^f are
// exactly -(x * 1) and -(x / 10^f), -0 included.
constexpr double kSign[] = {1, -1};
constexpr double kSignedPow10[2][15] = {
    {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14},
    {-1e0, -1e1, -1e2, -1e3, -1e4, -1e5, -1e6, -1e7, -1e8, -1e9, -1e10, -1e11, -1e12, -1e13,
     -1e14}};

constexpr uint64_t kPow10Int[] = {1,
                                  10,
                                  100,
                                  1000,
                                  10000,
                                  100000,
                                  1000000,
                                  10000000,
                                  100000000,
                                  1000000000,
                                  10000000000,
                                  100000000000,
                                  1000000000000,
                                  10000000000000,
                                  100000000000000};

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

// Set bits of x (SWAR: std::popcount is a library call on CPUs without a
// population count instruction in the build's baseline).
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

// Value of the n (1..15) ASCII digits at s: a second word for n > 8 (times
// of logs at rates such as 1024 or 6400 Hz have 8 to 10 decimals).
inline uint64_t DigitsAt(const char* s, int n) {
  uint64_t w;
  std::memcpy(&w, s, 8);
  if (n <= 8) return DigitsValueAny(w, n);
  uint64_t w2;
  std::memcpy(&w2, s + 8, 8);
  return DigitsValue(w, 8) * kPow10Int[n - 8] + DigitsValueAny(w2, n - 8);
}

// The run of ASCII digits at q: its length, 0..15, or 16 for a longer run,
// and for 1..15 its value. Reads up to 16 bytes at q.
[[gnu::always_inline]] inline int DigitRun(const char* q, uint64_t* value) {
  uint64_t w;
  std::memcpy(&w, q, 8);
  const int k = LeadingDigits(w);
  if (k < 8) {
    if (k > 0) *value = DigitsValue(w, k);
    return k;
  }
  uint64_t w2;
  std::memcpy(&w2, q + 8, 8);
  const int k2 = LeadingDigits(w2);
  if (k2 == 8) return 16;
  *value = k2 == 0 ? DigitsValue(w, 8) : DigitsValue(w, 8) * kPow10Int[k2] + DigitsValue(w2, k2);
  return 8 + k2;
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

// SkipBlanks for a delimited line: a tab that is the delimiter is not a
// blank (delim 0, whitespace columns: every blank is one).
const char* SkipPadding(const char* p, const char* end, char delim) {
  while (p < end && IsBlank(*p) && *p != delim) ++p;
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

// ------------------------------------------------------------ parse plan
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

std::string ColumnLabel(const ParsePlan& plan, int col) {
  return "column " + std::to_string(col + 1) + " ('" + plan.col_name[col] + "')";
}

// True for a field that is a number, but not a finite double: NaN, Inf
// (any case, signed) or out of the double range (1e999).
bool NonFiniteText(std::string_view s) {
  if (!s.empty() && (s[0] == '-' || s[0] == '+')) s.remove_prefix(1);
  const auto starts = [&](const char* w) {
    if (s.size() < 3) return false;
    for (int i = 0; i < 3; ++i) {
      if (std::tolower(static_cast<unsigned char>(s[i])) != w[i]) return false;
    }
    return true;
  };
  if (starts("nan") || starts("inf")) return true;
  double v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  return ec == std::errc::result_out_of_range && ptr == s.data() + s.size();
}

// Describes the bad field of column `col` (at field_start) in *err.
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
    SetError(err, line, column, BadLineReason::kBinary,
             "binary data (byte " + std::string(buf) + ") in " + ColumnLabel(plan, col) +
                 " where a number was expected",
             "this is not a text log here: the file is damaged, or compressed with something "
             "other than gzip");
  } else if (trimmed.empty()) {
    SetError(err, line, column, BadLineReason::kNotANumber, ColumnLabel(plan, col) + " is empty",
             "every row needs a number in every mapped column; fill or delete the row");
  } else {
    SetError(err, line, column,
             NonFiniteText(trimmed) ? BadLineReason::kNonFinite : BadLineReason::kNotANumber,
             ColumnLabel(plan, col) + ": '" + Printable(trimmed) + "' is not a finite number",
             "write plain decimal numbers (e.g. -12.5 or 1.2e-3); NaN and Inf are not accepted");
  }
}

void FieldCountError(const ParsePlan& plan, const char* line_start, const char* line_end,
                     const char* at, int fields, uint32_t line, ParseError* err) {
  SetError(
      err, line, static_cast<int>(at - line_start) + 1,
      fields < plan.ncols ? BadLineReason::kTooFewFields : BadLineReason::kTooManyFields,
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
          err, line, static_cast<int>(field_start - line_start) + 1, BadLineReason::kBadPoseId,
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
// [-]digits[.digits] (at most 15 digits, no blanks, no exponent) and a '\n'
// (or "\r\n") at the end. FastNumber and FastLine parse those in one pass
// over the bytes, with the same results as ParseNumber (the mantissa is below
// 10^15 < 2^53, so the single rounding of mantissa / 10^k is the correctly
// rounded value). Anything else (blanks, comments, exponents, long numbers,
// errors) returns nullptr and the line goes through the general path, which
// also words the errors.

// Parses the number at q followed by `term`; returns the position of `term`
// or nullptr. Reads at most kParsePadding bytes past any byte it consumes;
// the text must be followed by kParsePadding bytes that are not digits.
[[gnu::always_inline]] inline const char* FastNumber(const char* q, char term, double* out) {
  const bool neg = *q == '-';
  q += neg;
  uint64_t m;
  const int k = DigitRun(q, &m);
  if (k == 0 || k > 15) return nullptr;
  q += k;
  double v;
  if (*q == '.') {
    ++q;
    uint64_t frac;
    const int f = DigitRun(q, &frac);
    if (f == 0 || k + f > 15) return nullptr;
    m = m * kPow10Int[f] + frac;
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
      // An unmapped field ends at the next delimiter, also in the last
      // column (one more delimiter there is one field too many).
      while (q < end && *q != delim && *q != '\n') ++q;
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

// Value of the plain decimal field [s, s + len) ([-]digits[.digits], at
// most 15 digits); false for anything else. The same value as ParseNumber.
[[gnu::always_inline]] inline bool FieldValue(const char* s, int len, double* out) {
  const bool neg = *s == '-';
  s += neg;
  len -= neg;
  if (len <= 0 || len > 16) return false;
  uint64_t m;
  const int k = DigitRun(s, &m);
  double v;
  if (k >= len) {
    if (k != len || k > 15) return false;  // (a digit cannot follow the field)
    v = static_cast<double>(m);
  } else {
    if (k == 0 || s[k] != '.') return false;
    const int f = len - k - 1;
    if (f <= 0 || k + f > 15) return false;
    uint64_t frac;
    if (DigitRun(s + k + 1, &frac) != f) return false;
    m = m * kPow10Int[f] + frac;
    v = static_cast<double>(m) / kPow10[f];
  }
  *out = neg ? -v : v;
  return true;
}

// The pose checks of StoreFastField on the all-mapped path's double: an
// integer in -1 .. 2e9. false: another path decides (and reports it).
inline bool FastPoseId(double v, int32_t* id) {
  if (!(v >= -1 && v <= 2e9)) return false;
  const auto i = static_cast<int32_t>(v);
  if (static_cast<double>(i) != v) return false;  // not an integer
  *id = i;
  return true;
}

// The field loop of MaskLineAllMapped, one field at a time: plain fields of
// at most 15 digits. false: another path must convert the line (fields
// stored so far are discarded).
[[gnu::always_inline]] inline bool FieldsScalar(const ParsePlan& plan, const char* p,
                                                uint64_t minus, uint64_t dot, uint64_t seps,
                                                char* row_bytes) {
  const uint8_t* code = plan.fast_code.data();
  int start = 0;
  // The points not yet consumed: those of the fields before this one are
  // cleared as the loop passes them, so the lowest is this field's (if any).
  uint64_t dots = dot;
  do {  // once per field (seps has ncols >= 1 bits)
    const int end = __builtin_ctzll(seps);
    seps &= seps - 1;
    const int neg = static_cast<int>((minus >> start) & 1);
    const int ds = start + neg;
    const uint64_t fdot = dots & ((uint64_t{1} << end) - 1);
    const int len = end - ds;  // digits and the point
    double v;
    if (fdot == 0) {
      if (len > 15) return false;
      v = static_cast<double>(DigitsAt(p + ds, len)) * kSign[neg];
    } else {
      dots &= dots - 1;
      if ((fdot & (fdot - 1)) != 0) return false;  // two dots
      const int dp = __builtin_ctzll(fdot);
      const int k = dp - ds, f = end - dp - 1;  // k, f >= 1 (checked on the masks)
      uint64_t mant;
      if (len <= 9) {
        // At most 8 digits: both sides of the point in one word, the bytes
        // below the point from p + ds and those above it from p + ds + 1.
        uint64_t lo, hi;
        std::memcpy(&lo, p + ds, 8);
        std::memcpy(&hi, p + ds + 1, 8);
        const uint64_t below = ~uint64_t{0} >> (64 - 8 * k);  // k <= 7 here
        mant = DigitsValue((lo & below) | (hi & ~below), len - 1);
      } else {
        if (len > 16) return false;  // more than 15 digits
        mant = DigitsAt(p + ds, k) * kPow10Int[f] + DigitsAt(p + dp + 1, f);
      }
      // mant < 10^15; -x / 10^f is -(x / 10^f) exactly, -0 included.
      v = static_cast<double>(static_cast<int64_t>(mant)) / kSignedPow10[neg][f];
    }
    std::memcpy(row_bytes + *code, &v, sizeof(double));
    ++code;
    start = end + 1;
  } while (seps != 0);
  return true;
}

// The masks of a plain all-mapped line that its field conversion needs
// (bit i: byte p[i]): the bytes of its content (no line break or CR), the
// signs, the points, the delimiters, and seps = the delimiters and the end.
struct FieldMasks {
  uint64_t content, minus, dot, delims, seps;
};

// The whole row of a plain all-mapped line, one field at a time
// (FieldsScalar, then the pose checks of StoreFastField and the time scale).
// false: another path must parse the line.
[[gnu::always_inline]] inline bool StoreFieldsScalar(const ParsePlan& plan, const char* p,
                                                     const FieldMasks& f, LogRow* row) {
  char* const row_bytes = reinterpret_cast<char*>(row);
  if (!FieldsScalar(plan, p, f.minus, f.dot, f.seps, row_bytes)) return false;
  if (plan.pose_col >= 0) {
    double v;
    std::memcpy(&v, row_bytes + offsetof(LogRow, pose), sizeof(double));
    if (!FastPoseId(v, &row->pose)) return false;
  }
  if (plan.fast_time) row->t *= plan.time_scale;
  return true;
}

// ------------------------------------------------------------ line masks
// Where the 64 bytes at p hold a line break, the delimiter, an ASCII digit,
// '.' and '-' (bit i for p[i]): one mask per byte class, from 8 words of 8
// bytes each, exact byte by byte (no carries between bytes).
struct LineMasks {
  uint64_t nl = 0, delim = 0, digit = 0, dot = 0, minus = 0;
};

constexpr uint64_t kOnes = 0x0101010101010101ull;
constexpr uint64_t kHigh = 0x8080808080808080ull;
constexpr uint64_t kLow7 = 0x7F7F7F7F7F7F7F7Full;

// The delimiter in every byte of a word, made once per block: made per line
// from plan.delim (which the row stores may alias, so it is reloaded) it
// would be a store-to-load stall on every line.
struct MaskConsts {
  explicit MaskConsts(char d) : delim(kOnes * static_cast<unsigned char>(d)) {}
  uint64_t delim;
};

// The top bit of each zero byte of x.
inline uint64_t ZeroBytes(uint64_t x) { return ~(((x & kLow7) + kLow7) | x) & kHigh; }
// The top bit of each digit byte of w.
inline uint64_t DigitBytes(uint64_t w) {
  const uint64_t lo = w & kLow7;  // bit 7 of lo + 0x50 set iff byte >= '0', of lo + 0x46 iff > '9'
  return (lo + 0x5050505050505050ull) & ~(lo + 0x4646464646464646ull) & ~w & kHigh;
}
// Bit k: the top bit of byte k of x, whose other bits are clear (the
// products of the multiply land on distinct bits: no carries).
inline uint64_t TopBits(uint64_t x) { return (x * 0x0002040810204081ull) >> 56; }

// The masks of the 64 bytes at p: nl and delim, and with kSyntax also
// digit, dot and minus. Two implementations, chosen per block by ParseBlock:
// PortableMasks (SSE2, which every x86-64 CPU has, 16 bytes per compare; the
// word arithmetic above elsewhere) and, on x86-64 CPUs with AVX-512BW,
// Avx512Masks (64 bytes per compare, straight into a bit mask).
struct PortableMasks {
  template <bool kSyntax>
  [[gnu::always_inline]] static void At(const char* p, const MaskConsts& k, LineMasks* m) {
#if defined(__SSE2__)
    const __m128i nl = _mm_set1_epi8('\n'), delim = _mm_set1_epi8(static_cast<char>(k.delim));
    for (int i = 0; i < 4; ++i) {
      const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 16 * i));
      const auto bits = [i](__m128i x) {
        return static_cast<uint64_t>(static_cast<uint32_t>(_mm_movemask_epi8(x))) << (16 * i);
      };
      m->nl |= bits(_mm_cmpeq_epi8(v, nl));
      m->delim |= bits(_mm_cmpeq_epi8(v, delim));
      if constexpr (kSyntax) {
        const __m128i d = _mm_sub_epi8(v, _mm_set1_epi8('0'));
        m->dot |= bits(_mm_cmpeq_epi8(v, _mm_set1_epi8('.')));
        m->minus |= bits(_mm_cmpeq_epi8(v, _mm_set1_epi8('-')));
        m->digit |= bits(_mm_cmpeq_epi8(_mm_min_epu8(d, _mm_set1_epi8(9)), d));  // d <= 9
      }
    }
#else
    for (int i = 0; i < 8; ++i) {
      uint64_t w;
      std::memcpy(&w, p + 8 * i, 8);
      const int at = 8 * i;
      m->nl |= TopBits(ZeroBytes(w ^ (kOnes * '\n'))) << at;
      m->delim |= TopBits(ZeroBytes(w ^ k.delim)) << at;
      if constexpr (kSyntax) {
        m->dot |= TopBits(ZeroBytes(w ^ (kOnes * '.'))) << at;
        m->minus |= TopBits(ZeroBytes(w ^ (kOnes * '-'))) << at;
        m->digit |= TopBits(DigitBytes(w)) << at;
      }
    }
#endif
  }
  // The row of a plain all-mapped line (MaskLineAllMapped); false: another
  // path must parse it.
  [[gnu::always_inline]] static bool Fields(const ParsePlan& plan, const char* p,
                                            const FieldMasks& f, LogRow* row) {
    return StoreFieldsScalar(plan, p, f, row);
  }
};

#if CHAMBERCAL_AVX512_PARSER
// Fields stores LogRow's doubles as eight from one register and one more.
static_assert(offsetof(LogRow, t) == 0 && offsetof(LogRow, v) + 5 * sizeof(double) == 64 &&
                  offsetof(LogRow, pose) == 72,
              "LogRow layout");

// Byte tables of Avx512Masks::Fields: 0..63; the field (0..15) whose 8-byte
// lane a byte is in, for the lanes of fields 0..7 and 8..15; 56 + the
// byte's place in its lane.
struct alignas(64) ByteTable {
  uint8_t b[64];
};
constexpr ByteTable MakeIota() {
  ByteTable t{};
  for (int i = 0; i < 64; ++i) t.b[i] = static_cast<uint8_t>(i);
  return t;
}
constexpr ByteTable MakeLaneField(int half) {
  ByteTable t{};
  for (int i = 0; i < 64; ++i) t.b[i] = static_cast<uint8_t>(8 * half + i / 8);
  return t;
}
constexpr ByteTable MakeLanePlace() {
  ByteTable t{};
  for (int i = 0; i < 64; ++i) t.b[i] = static_cast<uint8_t>(56 + i % 8);
  return t;
}
constexpr ByteTable kIota = MakeIota();
constexpr ByteTable kLaneField[2] = {MakeLaneField(0), MakeLaneField(1)};
constexpr ByteTable kLanePlace = MakeLanePlace();

// Compiled for AVX-512 by their target attribute, and inlined only into
// ParseBlockAvx512, which has the same target: nothing else of the program
// has AVX-512 instructions, so a CPU without them never meets one. (Not
// always_inline: GCC checks that attribute against the intermediate
// callers, which have the default target; ParseBlockAvx512 flattens.)
struct Avx512Masks {
  template <bool kSyntax>
  [[gnu::target(CHAMBERCAL_AVX512_TARGET)]] static void At(const char* p, const MaskConsts& k,
                                                          LineMasks* m) {
    const __m512i v = _mm512_loadu_si512(p);
    m->nl = _mm512_cmpeq_epi8_mask(v, _mm512_set1_epi8('\n'));
    m->delim = _mm512_cmpeq_epi8_mask(v, _mm512_set1_epi8(static_cast<char>(k.delim)));
    if constexpr (kSyntax) {
      m->dot = _mm512_cmpeq_epi8_mask(v, _mm512_set1_epi8('.'));
      m->minus = _mm512_cmpeq_epi8_mask(v, _mm512_set1_epi8('-'));
      m->digit = _mm512_cmple_epu8_mask(_mm512_sub_epi8(v, _mm512_set1_epi8('0')),
                                        _mm512_set1_epi8(9));
    }
  }

  // PortableMasks::Fields with all fields of the line converted at once
  // (AllFields), one field at a time where that declines.
  [[gnu::target(CHAMBERCAL_AVX512_TARGET)]] static bool Fields(const ParsePlan& plan,
                                                               const char* p, const FieldMasks& f,
                                                               LogRow* row) {
    return AllFields(plan, p, f, row) || StoreFieldsScalar(plan, p, f, row);
  }

 private:
  [[gnu::target(CHAMBERCAL_AVX512_TARGET)]] static __m512i Table(const ByteTable& t) {
    return _mm512_load_si512(t.b);
  }

  // The integers of 8-byte lanes of digit values (most significant first).
  [[gnu::target(CHAMBERCAL_AVX512_TARGET)]] static __m512i LanesValue(__m512i d) {
    d = _mm512_maddubs_epi16(d, _mm512_set1_epi16(0x010A));   // 10 d0 + d1, ...
    d = _mm512_madd_epi16(d, _mm512_set1_epi32(0x00010064));  // 100 d01 + d23, ...
    return _mm512_add_epi64(_mm512_maskz_mul_epu32(0xFF, d, _mm512_set1_epi64(10000)),
                            _mm512_maskz_srli_epi64(0xFF, d, 32));  // hi 4 x 10^4 + lo 4
  }

  // The conversions of FieldsScalar for all fields of the line at once (up
  // to 16 fields of at most 15 digits, point excluded), eight per register,
  // without a loop over the fields:
  //  - VPCOMPRESSB drops the signs and points from the line (the digits of a
  //    field become contiguous, the delimiters stay), PEXT maps the masks to
  //    the compressed line, and VPCOMPRESSB of 0..63 gives every field's
  //    end, start and first decimal there;
  //  - VPERMB gathers each field's last 8 digits right-aligned into its
  //    8-byte lane (the bytes before its start zeroed), and when a field has
  //    more, its 7 digits before those into another; VPMADDUBSW / VPMADDWD /
  //    VPMULUDQ combine them to the integer (exact, < 10^15), VCVTQQ2PD
  //    converts it (exact, < 2^53), VDIVPD divides by 10^f (1 for an integer
  //    field), correctly rounded, and the sign is flipped (x * -1 and
  //    x / -10^f are -(x) and -(x / 10^f) exactly): the same value as
  //    FieldsScalar's and from_chars'.
  // The row is stored from the registers with the plan's row_* members. The
  // syntax is checked by the caller. false, nothing stored: a field is
  // outside these limits or has two points.
  [[gnu::target(CHAMBERCAL_AVX512_TARGET)]] static bool AllFields(const ParsePlan& plan,
                                                                  const char* p,
                                                                  const FieldMasks& m,
                                                                  LogRow* row) {
    const int ncols = plan.ncols;  // == the fields of the line (checked)
    if (ncols > 16) return false;
    // Full masks on the permutes, shifts and conversions: their unmasked
    // forms pass an undefined vector that GCC 12 warns about.
    constexpr __mmask64 kAll = ~__mmask64{0};
    // Decimals: from each point up to its field's end (the subtraction
    // borrows from the end); a second point of a field would be inside.
    const uint64_t frac = (m.seps - (m.dot << 1)) & ~m.seps;
    if ((frac & m.dot) != 0) return false;
    const uint64_t keep = (m.content & ~(m.minus | m.dot)) | m.seps;  // digits and separators
    const uint64_t sep_c = _pext_u64(m.seps, keep);
    // One mark per field: its first decimal, or its end when it has none.
    const uint64_t mark_c = _pext_u64((m.dot << 1) | (m.seps & ~(frac << 1)), keep);
    const uint64_t negs = _pext_u64(m.minus, ((m.delims << 1) | 1) & m.content);  // bit j: field j
    const __m512i iota = Table(kIota);
    const __m512i digits = _mm512_maskz_compress_epi8(
        keep, _mm512_sub_epi8(_mm512_loadu_si512(p), _mm512_set1_epi8('0')));
    const __m512i end = _mm512_maskz_compress_epi8(sep_c, iota);   // byte j: end of field j
    const __m512i dec = _mm512_maskz_compress_epi8(mark_c, iota);  // its first decimal or end
    const __m512i start = _mm512_maskz_add_epi8(                   // end of field j - 1, + 1
        ~uint64_t{1},
        _mm512_maskz_permutexvar_epi8(kAll, _mm512_sub_epi8(iota, _mm512_set1_epi8(1)), end),
        _mm512_set1_epi8(1));
    const __m512i nd = _mm512_sub_epi8(end, start);  // digits
    const __m512i nf = _mm512_sub_epi8(end, dec);    // decimals
    const uint64_t fields = (uint64_t{1} << ncols) - 1;
    if ((_mm512_cmpgt_epu8_mask(nd, _mm512_set1_epi8(15)) & fields) != 0) return false;
    // Fields of more than 8 digits (bit j: field j), which take a second
    // gather in their half of the line.
    const uint64_t long_fields = _mm512_cmpgt_epu8_mask(nd, _mm512_set1_epi8(8)) & fields;
    const __m512d pow10 = _mm512_setr_pd(1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7);
    const __m512d pow10_hi = _mm512_setr_pd(1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15);
    const __m512i place = Table(kLanePlace);
    __m512d vals[2] = {_mm512_setzero_pd(), _mm512_setzero_pd()};
    long long pose_digits = 0;  // the pose field's integer, before the conversion
    for (int h = 0; h * 8 < ncols; ++h) {
      const __m512i lane_field = Table(kLaneField[h]);
      // Byte b of field j's lane reads compressed byte end_j - 8 + b (+ 64:
      // VPERMB reads the index modulo 64; every byte stays below 128), when
      // that is at or after start_j.
      const __m512i ix =
          _mm512_add_epi8(_mm512_maskz_permutexvar_epi8(kAll, lane_field, end), place);
      const __m512i first = _mm512_add_epi8(
          _mm512_maskz_permutexvar_epi8(kAll, lane_field, start), _mm512_set1_epi8(64));
      __m512i d =
          LanesValue(_mm512_maskz_permutexvar_epi8(_mm512_cmpge_epu8_mask(ix, first), ix, digits));
      // The digits 9..15 from the end (byte end_j - 16 + b), when a field of
      // this half has them.
      if ((long_fields >> (8 * h) & 0xFF) != 0) {
        const __m512i ix_hi = _mm512_sub_epi8(ix, _mm512_set1_epi8(8));
        const __m512i hi = LanesValue(
            _mm512_maskz_permutexvar_epi8(_mm512_cmpge_epu8_mask(ix_hi, first), ix_hi, digits));
        d = _mm512_add_epi64(_mm512_maskz_mul_epu32(0xFF, hi, _mm512_set1_epi64(100000000)), d);
      }
      if (plan.pose_col >> 3 == h) {
        pose_digits = _mm_cvtsi128_si64(_mm512_maskz_extracti64x2_epi64(
            0x3, _mm512_maskz_permutexvar_epi64(0xFF, _mm512_set1_epi64(plan.pose_col & 7), d),
            0));
      }
      __m512d v = _mm512_cvtepi64_pd(d);
      __m128i f = _mm512_maskz_extracti32x4_epi32(0xF, nf, 0);  // bytes 0..15
      if (h == 1) f = _mm_srli_si128(f, 8);
      v = _mm512_div_pd(
          v, _mm512_maskz_permutex2var_pd(0xFF, pow10, _mm512_maskz_cvtepu8_epi64(0xFF, f),
                                          pow10_hi));  // 10^f, f = 0..15
      vals[h] =
          _mm512_mask_xor_pd(v, static_cast<__mmask8>(negs >> (8 * h)), v, _mm512_set1_pd(-0.0));
    }
    // The row from the registers (through memory, each value would wait for
    // the forwarding of the 64-byte store to an 8-byte load): the pose
    // first, which may still send the line to FieldsScalar (and on to the
    // checks that report it).
    if (plan.pose_col >= 0) {
      if ((_mm512_test_epi8_mask(nf, nf) >> plan.pose_col & 1) == 0) {
        // No decimals: the integer itself, off the division's path (the same
        // checks: -1 .. 2e9; "-0" is 0).
        const long long id = (negs >> plan.pose_col & 1) ? -pose_digits : pose_digits;
        if (id < -1 || id > 2000000000) return false;
        row->pose = static_cast<int32_t>(id);
      } else {
        const double v = _mm512_cvtsd_f64(
            _mm512_permutex2var_pd(vals[0], _mm512_set1_epi64(plan.pose_col), vals[1]));
        if (!FastPoseId(v, &row->pose)) return false;
      }
    }
    const __m512d first8 = _mm512_maskz_permutex2var_pd(
        plan.row_mask, vals[0], _mm512_load_si512(plan.row_col.data()), vals[1]);
    _mm512_storeu_pd(&row->t, _mm512_mul_pd(first8, _mm512_load_pd(plan.row_scale.data())));
    if (plan.row_col8 >= 0) {
      row->v[5] = _mm512_cvtsd_f64(
          _mm512_permutex2var_pd(vals[0], _mm512_set1_epi64(plan.row_col8), vals[1]));
    }
    return true;
  }
};
#endif

// The offset of the line break that ends the line at p, from the line-break
// mask of its 64 bytes and the bytes of text there (`limit`); -1 when there
// is none in them or the line is longer than max_line.
inline int MaskLineEnd(uint64_t nl, size_t limit, size_t max_line) {
  if (limit < 64) nl &= (uint64_t{1} << limit) - 1;
  if (nl == 0) return -1;
  const int line_end = __builtin_ctzll(nl);
  return static_cast<size_t>(line_end) > max_line ? -1 : line_end;
}

// FastLine for a line of at most 63 bytes: the field boundaries come from
// byte masks of the 64 bytes at p, so the fields parse independently of
// each other. `limit` = bytes of text from p. nullptr: use FastLine.
template <class Masks>
[[gnu::always_inline]] inline const char* MaskLine(const ParsePlan& plan, const MaskConsts& consts,
                                                   const char* p, size_t limit, LogRow* row) {
  LineMasks masks;
  Masks::template At<false>(p, consts, &masks);
  const int line_end = MaskLineEnd(masks.nl, limit, plan.max_line);
  if (line_end < 0) return nullptr;
  const uint64_t upto = (uint64_t{2} << line_end) - 1;  // bits 0 .. line_end
  uint64_t seps = (masks.delim & upto) | (uint64_t{1} << line_end);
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

// MaskLine for layouts whose every column is mapped: the syntax of all
// fields ([-]digits[.digits]) is checked on the masks of the whole line at
// once, so each field only converts its digits. The same values as
// FieldValue. nullptr: use the other paths.
template <class Masks>
[[gnu::always_inline]] inline const char* MaskLineAllMapped(const ParsePlan& plan,
                                                            const MaskConsts& consts, const char* p,
                                                            size_t limit, LogRow* row) {
  LineMasks m;
  Masks::template At<true>(p, consts, &m);
  const int line_end = MaskLineEnd(m.nl, limit, plan.max_line);
  if (line_end < 0) return nullptr;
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
  const uint64_t seps = delims | (uint64_t{1} << content_end);
  if (BitCount(seps) != plan.ncols) return nullptr;  // too few or too many fields
  if (!Masks::Fields(plan, p, FieldMasks{content, minus, dot, delims, seps}, row)) return nullptr;
  return p + line_end + 1;
}

// Where ParseBlock puts its rows. With kStream (a reader with parse
// threads: another core reads the rows) they pass through a stage of
// RowBuffer::kGroup rows on the stack and go to the batch a group (11 cache
// lines) at a time with streaming (non-temporal) stores where the CPU has
// them: normal stores would first take each cache line back from the core
// that read the rows of the batch before. Without kStream they are written
// in place (the same core reads them next).
template <bool kStream>
class RowStage {
 public:
  explicit RowStage(RowBuffer* out) : out_(out) {}
  ~RowStage() {
    if constexpr (!kStream) {
      if (pending_) out_->pop_back();
      return;
    }
    for (size_t i = 0; i < n_; ++i) out_->emplace_back(rows_[i]);
#if defined(__SSE2__)
    _mm_sfence();  // the stores reach memory before the batch is handed over
#endif
  }
  RowStage(const RowStage&) = delete;
  RowStage& operator=(const RowStage&) = delete;
  // The row being parsed (the same one again until Keep()), to be assigned
  // before it is read.
  LogRow& Next() {
    if constexpr (kStream) return rows_[n_];
    if (!pending_) {
      pending_ = true;
      return out_->AppendUninitialized();
    }
    return out_->back();
  }
  // Rows kept so far.
  size_t Kept() const {
    if constexpr (kStream) return out_->size() + n_;
    return out_->size() - (pending_ ? 1 : 0);
  }
  // Keeps it.
  void Keep() {
    if constexpr (!kStream) {
      pending_ = false;
    } else {
      if (++n_ < RowBuffer::kGroup) return;
      StreamGroup();
    }
  }

 private:
  void StreamGroup() {
    unsigned char* dst = out_->GroupSlot();
    const auto* src = reinterpret_cast<const unsigned char*>(rows_);
    constexpr size_t kBytes = sizeof(rows_);
    static_assert(kBytes % 64 == 0, "a group is whole cache lines");
#if defined(__SSE2__)
    // The streaming store of the x86-64 baseline (a copy of the same bytes).
    for (size_t i = 0; i < kBytes; i += 16) {
      _mm_stream_si128(reinterpret_cast<__m128i*>(dst + i),
                       _mm_load_si128(reinterpret_cast<const __m128i*>(src + i)));
    }
#else
    std::memcpy(dst, src, kBytes);
#endif
    out_->Commit(RowBuffer::kGroup);
    n_ = 0;
  }

  alignas(64) LogRow rows_[kStream ? RowBuffer::kGroup : 1];
  size_t n_ = 0;
  bool pending_ = false;  // without kStream: out_->back() is Next()'s row, not kept yet
  RowBuffer* out_;
};

// ------------------------------------------------------------ general path
// The functions of the general path are noinline: they stay baseline code
// also where ParseBlockAvx512 flattens the block loop.

// The error of a line longer than max_line.
[[gnu::noinline]] void LongLineError(const ParsePlan& plan, uint32_t line, ParseError* err) {
  SetError(err, line, 1, BadLineReason::kLongLine,
           "line is longer than " + std::to_string(plan.max_line) + " bytes",
           "this is not a line-oriented text log (binary data or missing line breaks)");
}

// The fields of the delimited line [p, e) (no line break) into *row; false
// after describing the first problem in *err.
[[gnu::noinline]] bool ParseDelimitedFields(const ParsePlan& plan, const char* p, const char* e,
                                            uint32_t line, LogRow* row, ParseError* err) {
  const char delim = plan.delim;
  const int ncols = plan.ncols;
  const char* q = p;
  for (int c = 0; c < ncols; ++c) {
    const int f = plan.col_field[c];
    const char* field_start = q;
    if (f >= 0) {
      q = SkipPadding(q, e, delim);
      double value;
      const char* ne = ParseNumber(q, e, &value);
      if (ne == nullptr) {
        if (q == e && c + 1 < ncols) {
          FieldCountError(plan, p, e, e, c + 1, line, err);
        } else {
          FieldError(plan, p, field_start, e, c, line, err);
        }
        return false;
      }
      q = SkipPadding(ne, e, delim);
      if (q < e && *q != delim) {
        FieldError(plan, p, field_start, e, c, line, err);
        return false;
      }
      if (!StoreField(plan, f, value, p, field_start, q, c, line, row, err)) return false;
    } else {
      const void* d = std::memchr(q, delim, static_cast<size_t>(e - q));
      q = d ? static_cast<const char*>(d) : e;
    }
    if (c + 1 < ncols) {
      if (q >= e) {
        FieldCountError(plan, p, e, e, c + 1, line, err);
        return false;
      }
      ++q;  // the delimiter
    } else if (q < e) {
      int fields = ncols;
      for (const char* r = q; r < e; ++r) fields += (*r == delim);
      FieldCountError(plan, p, e, q, fields, line, err);
      return false;
    }
  }
  return true;
}

// ParseDelimitedFields for columns separated by runs of blanks.
[[gnu::noinline]] bool ParseBlankSeparatedFields(const ParsePlan& plan, const char* p,
                                                 const char* e, uint32_t line, LogRow* row,
                                                 ParseError* err) {
  const int ncols = plan.ncols;
  const char* q = SkipBlanks(p, e);
  for (int c = 0; c < ncols; ++c) {
    if (q >= e) {
      FieldCountError(plan, p, e, e, c, line, err);
      return false;
    }
    const char* te = q;
    while (te < e && !IsBlank(*te)) ++te;
    const int f = plan.col_field[c];
    if (f >= 0) {
      double value;
      const char* ne = ParseNumber(q, te, &value);
      if (ne != te) {
        FieldError(plan, p, q, e, c, line, err);
        return false;
      }
      if (!StoreField(plan, f, value, p, q, te, c, line, row, err)) return false;
    }
    q = SkipBlanks(te, e);
  }
  if (q < e) {
    int fields = ncols;
    const char* r = q;
    while (r < e) {
      ++fields;
      while (r < e && !IsBlank(*r)) ++r;
      r = SkipBlanks(r, e);
    }
    FieldCountError(plan, p, e, q, fields, line, err);
    return false;
  }
  return true;
}

// A bad line that is cut short (too few fields, or a field that is not a
// number): at the end of the file, what a logger killed mid-line leaves.
bool CutShort(BadLineReason reason) {
  return reason == BadLineReason::kTooFewFields || reason == BadLineReason::kNotANumber;
}

// The bad line described in *err goes to out->skipped when the plan skips
// bad lines or it is the file's last line (`last`: no line break after it)
// cut short; then *err is cleared and true returned. False: it stays the
// block's error.
[[gnu::noinline]] bool SkipBadLine(const ParsePlan& plan, bool last, size_t rows_before,
                                   ParseError* err, RowBatch* out) {
  const bool cut = last && CutShort(err->reason);
  if (!cut && !(plan.skip_bad_lines && err->reason != BadLineReason::kLongLine)) return false;
  SkippedLine s;
  s.line_in_block = err->line;
  s.rows_before = static_cast<uint32_t>(rows_before);
  s.column = err->column;
  s.reason = cut ? BadLineReason::kCutShort : err->reason;
  s.message = std::move(err->message);
  out->skipped.push_back(std::move(s));
  *err = ParseError{};
  return true;
}

// Parses a whole block into rows: each line through the fast paths when it
// is plain, else through the general path (which also skips blank and
// comment lines). Stops at the first error.
template <bool kStream, class Masks>
[[gnu::always_inline]] inline void ParseBlockTo(const ParsePlan& plan, std::string_view text,
                                               RowBatch* out, uint32_t* lines, ParseError* err) {
  out->rows.clear();
  out->skipped.clear();
  const char* p = text.data();
  const char* const end = p + text.size();
  uint32_t line = 0;
  const bool fast = !plan.fast.empty();
  const MaskConsts consts(plan.delim);
  // Copied into each new row: cheaper than value-initialising it (a rep stos
  // on every row). Static: a copy on the stack is rebuilt on every row and
  // read back across that store.
  static constexpr LogRow blank{};
  RowStage<kStream> stage(&out->rows);
  while (p < end) {
    if (fast) {
      LogRow& row = stage.Next();
      row = blank;
      const size_t limit = static_cast<size_t>(end - p);
      const char* next = plan.fast_all_mapped
                             ? MaskLineAllMapped<Masks>(plan, consts, p, limit, &row)
                             : MaskLine<Masks>(plan, consts, p, limit, &row);
      if (next == nullptr) {
        row = LogRow{};
        next = FastLine(plan, p, end, &row);
      }
      if (next != nullptr) {
        row.line_in_block = line;
        row.offset = static_cast<uint32_t>(p - text.data());
        stage.Keep();
        ++line;
        p = next;
        continue;
      }
    }
    const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
    const char* le = nl ? nl : end;
    const char* next = nl ? nl + 1 : end;
    if (static_cast<size_t>(le - p) > plan.max_line) {
      LongLineError(plan, line, err);
      break;
    }
    const char* e = le;
    if (e > p && e[-1] == '\r') --e;
    const char* q = SkipPadding(p, e, plan.delim);
    if (q != e && *q != '#') {  // not a blank line or comment
      LogRow& row = stage.Next();
      row = LogRow{};
      row.line_in_block = line;
      row.offset = static_cast<uint32_t>(p - text.data());
      const bool ok = plan.delim != 0 ? ParseDelimitedFields(plan, p, e, line, &row, err)
                                      : ParseBlankSeparatedFields(plan, p, e, line, &row, err);
      if (ok) {
        stage.Keep();
      } else if (!SkipBadLine(plan, nl == nullptr, stage.Kept(), err, out)) {
        break;
      }
    }
    ++line;
    p = next;
  }
  *lines = line;
}

template <class Masks>
[[gnu::always_inline]] inline void ParseBlockWith(const ParsePlan& plan, std::string_view text,
                                                  RowBatch* out, uint32_t* lines,
                                                  ParseError* err) {
  if (plan.stream_rows) {
    ParseBlockTo<true, Masks>(plan, text, out, lines, err);
  } else {
    ParseBlockTo<false, Masks>(plan, text, out, lines, err);
  }
}

void ParseBlockPortable(const ParsePlan& plan, std::string_view text, RowBatch* out,
                        uint32_t* lines, ParseError* err) {
  ParseBlockWith<PortableMasks>(plan, text, out, lines, err);
}

#if CHAMBERCAL_AVX512_PARSER
// The whole block loop is inlined here (flatten: with Avx512Masks::Fields,
// which the inliner would leave as a call per line), so it is compiled for
// AVX-512; the general path and its errors (noinline) stay baseline code.
// ParseBlock calls it only where ParsePathAvailable says the CPU has the
// instructions.
[[gnu::target(CHAMBERCAL_AVX512_TARGET), gnu::flatten]] void ParseBlockAvx512(
    const ParsePlan& plan, std::string_view text, RowBatch* out, uint32_t* lines,
    ParseError* err) {
  ParseBlockWith<Avx512Masks>(plan, text, out, lines, err);
}
#endif

}  // namespace

const char* ParsePathName(ParsePath path) {
  return path == ParsePath::kAvx512 ? "avx512" : "portable";
}

bool ParsePathAvailable(ParsePath path) {
  if (path == ParsePath::kPortable) return true;
#if CHAMBERCAL_AVX512_PARSER
  static const bool avx512 = __builtin_cpu_supports("avx512f") &&
                             __builtin_cpu_supports("avx512bw") &&
                             __builtin_cpu_supports("avx512vl") &&
                             __builtin_cpu_supports("avx512dq") &&
                             __builtin_cpu_supports("avx512vbmi") &&
                             __builtin_cpu_supports("avx512vbmi2") &&
                             __builtin_cpu_supports("avx2") && __builtin_cpu_supports("bmi2") &&
                             __builtin_cpu_supports("fma") && __builtin_cpu_supports("popcnt");
  return avx512;
#else
  return false;
#endif
}

ParsePath WidestParsePath() {
  return ParsePathAvailable(ParsePath::kAvx512) ? ParsePath::kAvx512 : ParsePath::kPortable;
}

void ParseBlock(const ParsePlan& plan, std::string_view text, RowBatch* out, uint32_t* lines,
                ParseError* err) {
#if CHAMBERCAL_AVX512_PARSER
  if (plan.path == ParsePath::kAvx512) {
    ParseBlockAvx512(plan, text, out, lines, err);
    return;
  }
#endif
  ParseBlockPortable(plan, text, out, lines, err);
}

void SetUpFastPaths(ParsePlan* plan) {
  const char d = plan->delim;
  if (d == 0 || d == '\n' || d == '-' || d == '.' || IsDigit(d)) return;
  const size_t ncols = static_cast<size_t>(plan->ncols);
  plan->fast.assign(ncols, FastColumn{});
  plan->fast_code.clear();
  plan->fast_all_mapped = true;
  for (size_t c = 0; c < ncols; ++c) {
    FastColumn& fc = plan->fast[c];
    const int f = plan->col_field[c];
    if (f < 0) {
      fc.kind = FastColumn::kSkip;
      plan->fast_all_mapped = false;
    } else if (f == static_cast<int>(Field::kPose)) {
      fc.kind = FastColumn::kPose;
      plan->pose_col = static_cast<int>(c);
    } else if (f == static_cast<int>(Field::kT) && plan->time_scale != 1) {
      fc.kind = FastColumn::kTime;
      plan->fast_time = true;
    } else {
      LogRow probe;
      fc.kind = FastColumn::kDouble;
      fc.offset = static_cast<uint8_t>(reinterpret_cast<const char*>(Slot(f, &probe)) -
                                       reinterpret_cast<const char*>(&probe));
    }
    plan->fast_code.push_back(static_cast<uint8_t>(fc.kind == FastColumn::kDouble ? fc.offset
                                                   : fc.kind == FastColumn::kTime
                                                       ? offsetof(LogRow, t)
                                                       : offsetof(LogRow, pose)));
    if (fc.kind == FastColumn::kDouble || fc.kind == FastColumn::kTime) {
      const size_t slot = plan->fast_code.back() / sizeof(double);
      if (slot < 8) {
        plan->row_col[slot] = static_cast<int64_t>(c);
        plan->row_mask |= static_cast<uint8_t>(1u << slot);
        if (fc.kind == FastColumn::kTime) plan->row_scale[slot] = plan->time_scale;
      } else {
        plan->row_col8 = static_cast<int>(c);
      }
    }
  }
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
