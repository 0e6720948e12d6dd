// The line parser of the log reader (log_reader.cc), internal to ingest:
// the parse plan a reader builds from its header, and ParseBlock, which turns
// a block of whole lines into rows or the first bad line's error.
//
// One portable implementation (plain C++, with SSE2 byte masks on x86-64),
// and on x86-64 CPUs with AVX-512 one wider fast path chosen at run time
// (ParsePath below); both give the same rows and errors.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "ingest/log_reader.h"

namespace chambercal::ingest {

// Every text handed to ParseBlock (and to the number parser) has this many
// readable bytes past its end that are not digits: the parser reads 8 and 64
// bytes at a time.
inline constexpr size_t kParsePadding = 64;

inline bool IsDigit(char c) { return static_cast<unsigned char>(c - '0') < 10; }
inline bool IsBlank(char c) { return c == ' ' || c == '\t'; }

// The first bad line of a block.
struct ParseError {
  bool set = false;
  uint32_t line = 0;  // 0-based within the block
  int column = 0;     // 1-based, 0 = n/a
  BadLineReason reason = BadLineReason::kNotANumber;
  std::string message, hint;
};

// How the fast paths store a column.
struct FastColumn {
  enum Kind : uint8_t { kSkip, kDouble, kTime, kPose };
  Kind kind = kSkip;
  uint8_t offset = 0;  // kDouble: byte offset of the double in LogRow
};

// What ParseBlock needs to know of the layout.
// The two implementations of ParseBlock. They give the same rows and the
// same errors; they differ only in the fast path of plain lines: portable
// C++ (SSE2 byte masks on x86-64, fields converted one at a time), or on
// the x86-64 CPUs that have AVX-512 (with VBMI2) byte masks 64 bytes per
// instruction and all fields of a line converted at once (the measured gain
// is in ingest/bench/results).
enum class ParsePath : uint8_t { kPortable, kAvx512 };
const char* ParsePathName(ParsePath path);
// Whether this build and this CPU can run `path`.
bool ParsePathAvailable(ParsePath path);
// The fastest available path: what the log reader uses unless told otherwise.
ParsePath WidestParsePath();

struct ParsePlan {
  ParsePath path = ParsePath::kPortable;
  int ncols = 0;
  char delim = ',';               // 0: runs of blanks
  std::vector<int8_t> col_field;  // per column: its Field, -1 unmapped
  std::vector<std::string> col_name;
  double time_scale = 1;
  size_t max_line = 1u << 20;
  // Skip bad lines into RowBatch::skipped (LogReaderOptions::bad_lines).
  bool skip_bad_lines = false;
  // Rows go to the batch with streaming stores (set when other threads
  // read the rows; see RowStage in parse_block.cc).
  bool stream_rows = false;
  // The per-line fast paths (SetUpFastPaths): per column, empty for none.
  std::vector<FastColumn> fast;
  bool fast_all_mapped = false;  // no kSkip column
  // Per column, where the all-mapped path stores its double: a byte offset
  // in LogRow (kDouble: its slot; kTime: t, scaled after the line; kPose:
  // over LogRow::pose, checked and converted after the line).
  std::vector<uint8_t> fast_code;
  bool fast_time = false;  // a kTime column
  int pose_col = -1;       // the kPose column, -1 for none
  // Only for the AVX-512 path, which stores an all-mapped row from the
  // line's values in two registers (columns 0..7 and 8..15): LogRow's first
  // eight doubles (t .. v[4]) are the columns row_col[0..7] (a VPERMT2PD
  // index; row_mask bit i clear: that double is not mapped and stays 0),
  // v[5] is the column row_col8 (-1: not mapped); row_scale is time_scale
  // for t and 1 for the others (x * 1 is x).
  alignas(64) std::array<int64_t, 8> row_col{};
  alignas(64) std::array<double, 8> row_scale{1, 1, 1, 1, 1, 1, 1, 1};
  uint8_t row_mask = 0;
  int row_col8 = -1;
};

// Fills the fast-path members of `plan` from its delimiter, col_field and
// time_scale (no fast path for blank-separated columns or a delimiter that
// can be part of a number).
void SetUpFastPaths(ParsePlan* plan);

// Parses the whole lines of `text` (followed by kParsePadding readable
// bytes) into out->rows; *lines = lines consumed. Stops at the first bad
// line and describes it in *err, unless plan.skip_bad_lines (then the line
// goes to out->skipped, long lines excepted). A bad last line without a
// line break (the end of the file) that is cut short (too few fields, or a
// field that is not a number) goes to out->skipped as kCutShort in both modes.
void ParseBlock(const ParsePlan& plan, std::string_view text, RowBatch* out, uint32_t* lines,
                ParseError* err);

// Byte column (1-based) of column `col` in a line.
int ColumnOffset(const ParsePlan& plan, std::string_view line, int col);

// True when s holds a control byte other than tab and CR (or DEL); *which
// is the first.
bool HasBinaryByte(std::string_view s, unsigned char* which);

void SetError(ParseError* err, uint32_t line, int column, BadLineReason reason, std::string message,
              std::string hint);

}  // namespace chambercal::ingest
