// Streaming reader for IMU logs: chambercal log v1 (CSV with `# key: value`
// metadata and a header row) and foreign column layouts (other delimiters,
// no header, columns by index, no time column).
//
// The reader never holds the whole file: it reads blocks of
// LogReaderOptions::block_bytes with read(2) (or zlib's gzread for gzip
// input, detected by its magic bytes, not the file name), cuts them at the
// last newline and parses them into batches of rows, on worker threads when
// LogReaderOptions::threads > 1. Batches come out in file order and every
// line is parsed on its own, so the rows are identical whatever the number
// of threads. Memory is bounded by (in-flight blocks) x (block + its rows).
//
// Numbers are parsed exactly: correctly rounded, the same value as
// std::from_chars. Plain lines (every mapped field [-]digits[.digits] of at
// most 15 digits) take per-line fast paths that give the same values; any
// other line goes through the general path, which also words the errors.
// One portable parser (parse_block.h): the rows are the same on every CPU.
//
// Bad input throws chambercal::Error (kInput) at the first bad line in file
// order, naming the file, line and column, what is wrong and what to do;
// with BadLines::kSkip such a line is left out and listed in its batch
// (RowBatch::skipped) instead. A last line that the end of the file cuts
// short (no line break after it, too few fields or a field that is not a
// number) is what a killed logger leaves, not data: it is left out and
// listed as kCutShort in both modes. A complete last line without a line
// break is data.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/error.h"
#include "ingest/large_buffer.h"

namespace chambercal::ingest {

// The values a row can carry.
enum class Field : int {
  kT = 0,  // time [s]
  kTempC,  // sensor temperature [deg C] (or raw counts, see IngestOptions)
  kAx,
  kAy,
  kAz,  // accelerometer output
  kGx,
  kGy,
  kGz,        // gyroscope output
  kPose,      // pose plan id, -1 while moving
  kChamberC,  // chamber air temperature [deg C]
};
inline constexpr int kNumFields = 10;
// Canonical column name of a field ("t", "temp_c", "ax", ..., "pose", "chamber_c").
const char* FieldName(Field f);
inline Field FieldAt(int i) { return static_cast<Field>(i); }

// PX4 ULog input (a file that starts with the ULog magic, ingest/ulog_reader.h):
// the topic whose instance gives the rows. Text (UlogTopicName):
// "sensor_accel", "sensor_gyro", "sensor_combined".
enum class UlogTopic : uint8_t { kAccel, kGyro, kCombined };
struct UlogSelection {
  UlogTopic topic = UlogTopic::kAccel;
  int multi_id = 0;
  // List the damage that ends the rows (BadLines::kSkip) as a skipped line;
  // false for the second stream of a file already read for the first.
  bool report_damage = true;
};

// How the columns of a file map onto the fields.
struct ColumnMapping {
  // Source column of each field (index by Field):
  //   ""       the field's canonical name in the header (the default);
  //   "-"      the file has no such column;
  //   "#N"     the N-th column, 1-based (required when `header` is false);
  //   other    a header name.
  // With the default "", the fields pose and chamber_c are optional and
  // temp_c, ax..gz and t (unless rate_hz > 0) are required.
  std::array<std::string, kNumFields> source;
  // Field delimiter. ' ' means runs of spaces and tabs (leading blanks ignored).
  char delimiter = ',';
  // False: no header row; every present field must be given as "#N".
  bool header = true;
  // > 0 with no time column: t = (row index from 0) / rate_hz [s].
  double rate_hz = 0;
  // Factor from the file's time unit to seconds (1e-3 for milliseconds).
  double time_scale = 1;
  // A ULog file: which topic instance (the other fields do not apply).
  UlogSelection ulog;
  // A DataFlash file: which IMU instance (the IMU message's I field).
  int dataflash_imu = 0;

  // chambercal log v1: the defaults.
  static ColumnMapping ChambercalV1() { return {}; }
  // One file of imu_tk's pair: headerless whitespace columns `t x y z`;
  // `sensor_first_field` is Field::kAx or Field::kGx.
  static ColumnMapping ImuTk(Field sensor_first_field);
};

// What the reader does with a bad data line (LogReaderOptions::bad_lines).
// Text: "fail", "skip".
enum class BadLines { kFail, kSkip };
const char* BadLinesName(BadLines mode);
bool ParseBadLines(const std::string& name, BadLines* mode);

// Why a data line was not read as a row. Text (BadLineReasonName):
// "too_few_fields", "too_many_fields", "not_a_number" (junk or empty),
// "non_finite" (NaN, Inf, or out of the double range), "bad_pose_id" (not an
// integer >= -1), "binary_data" (a control byte), "cut_short_last_line",
// "damaged_binary_log" (a ULog or DataFlash file damaged or truncated: the
// rows end there).
// Lines longer than max_line_bytes are never skipped: a file without line
// breaks is not a log with a few bad lines.
enum class BadLineReason : uint8_t {
  kTooFewFields,
  kTooManyFields,
  kNotANumber,
  kNonFinite,
  kBadPoseId,
  kBinary,
  kCutShort,
  kDamaged,
  kLongLine,
};
inline constexpr int kNumBadLineReasons = 8;  // those a line can be skipped for
const char* BadLineReasonName(BadLineReason reason);

struct LogReaderOptions {
  ColumnMapping mapping;
  // kFail: the first bad data line throws (the default). kSkip: bad data
  // lines are left out of the rows and listed in RowBatch::skipped, for the
  // caller to count and limit (the reader itself sets no limit).
  BadLines bad_lines = BadLines::kFail;
  // Threads used to parse: 0 = one per hardware core (at most 4); 1 =
  // everything on the calling thread. With n > 1 the calling thread is one
  // of the n: it parses blocks whenever the one it needs next is not ready
  // yet, beside n - 1 workers. Plain files are read by the parse threads
  // themselves (one block at a time, in order, each then parsing the block
  // it read); gzip adds a thread that reads and decompresses. The rows do
  // not depend on it.
  int threads = 0;
  // Bytes read per block [bytes]. Larger blocks mean fewer hand-offs and
  // more memory: at most threads + 2 blocks and their rows (about 3 x the
  // block) are alive, and memory touched for the first time is what costs
  // on a virtual machine (see large_buffer.h).
  size_t block_bytes = 512u << 10;
  // Longest accepted line [bytes]; a longer line is an input error (a file
  // without line breaks, binary data).
  size_t max_line_bytes = 1u << 20;
  // Decompress gzip logs with ISA-L's inflate where the build has it (it
  // decompresses faster than zlib); false: zlib. The rows of an intact stream
  // do not depend on it; in a damaged one both report the damage, but its
  // detail, and how many rows come before it, may differ.
  bool use_isal = true;
  // Parse with the portable implementation even where the CPU has a faster
  // one (ingest/parse_block.h); the rows and errors are the same. For tests.
  bool portable_parser = false;
};

// A parsed row. Absent fields read 0 (pose: -1).
struct LogRow {
  double t = 0;
  double temp_c = 0;
  double chamber_c = 0;
  std::array<double, 6> v{};  // ax ay az gx gy gz
  int32_t pose = -1;
  uint32_t line_in_block = 0;  // 0-based line of this row within its batch
  uint32_t offset = 0;         // byte offset of the line in the batch text
};

static_assert(sizeof(LogRow) == 88 && alignof(LogRow) == 8, "LogRow layout");

// The rows of a batch: a vector of LogRow on 64-byte aligned storage (a
// LargeBuffer), so that groups of 8 rows (704 bytes, 11 cache lines) start
// on a cache line; the parser may write whole groups there with
// non-temporal stores (GroupSlot).
class RowBuffer {
 public:
  static constexpr size_t kGroup = 8;

  RowBuffer() = default;
  RowBuffer(RowBuffer&& o) noexcept
      : mem_(std::move(o.mem_)),
        data_(std::exchange(o.data_, nullptr)),
        size_(std::exchange(o.size_, 0)),
        capacity_(std::exchange(o.capacity_, 0)) {}
  RowBuffer& operator=(RowBuffer&& o) noexcept {
    mem_ = std::move(o.mem_);
    data_ = std::exchange(o.data_, nullptr);
    size_ = std::exchange(o.size_, 0);
    capacity_ = std::exchange(o.capacity_, 0);
    return *this;
  }

  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  LogRow* begin() { return data_; }
  LogRow* end() { return data_ + size_; }
  const LogRow* begin() const { return data_; }
  const LogRow* end() const { return data_ + size_; }
  LogRow& operator[](size_t i) { return data_[i]; }
  const LogRow& operator[](size_t i) const { return data_[i]; }
  LogRow& back() { return data_[size_ - 1]; }
  void clear() { size_ = 0; }
  void pop_back() { --size_; }
  void reserve(size_t n);
  LogRow& emplace_back(const LogRow& row = LogRow{}) {
    LogRow& r = AppendUninitialized();
    r = row;
    return r;
  }
  // A row at the end that the caller assigns before reading it.
  LogRow& AppendUninitialized() {
    if (size_ == capacity_) reserve(capacity_ < 64 ? 64 : 2 * capacity_);
    return data_[size_++];
  }
  // Room for kGroup more rows at the end, which the caller fills (every
  // byte) before reading them; it starts on a cache line when size() is a
  // multiple of kGroup. Then Commit(kGroup).
  unsigned char* GroupSlot() {
    if (size_ + kGroup > capacity_) reserve(2 * capacity_ + kGroup);
    return reinterpret_cast<unsigned char*>(data_ + size_);
  }
  void Commit(size_t n) { size_ += n; }

 private:
  LargeBuffer mem_;
  LogRow* data_ = nullptr;  // mem_.data()
  size_t size_ = 0, capacity_ = 0;
};

// A data line of a block that is not a row (LogReaderOptions::bad_lines).
struct SkippedLine {
  uint32_t line_in_block = 0;  // 0-based line within its batch
  uint32_t rows_before = 0;    // rows of the batch before it
  int column = 0;              // 1-based byte column of the problem, 0 = n/a
  BadLineReason reason = BadLineReason::kNotANumber;
  std::string message;  // what is wrong, as the error of kFail words it
};

// Rows of one block, in file order.
struct RowBatch {
  RowBuffer rows;
  std::vector<SkippedLine> skipped;  // in file order
  long long first_line = 0;  // 1-based line number of the block's first line
  std::string_view text;     // the block text (for error columns)
  long long seq = 0;
};

// What the file says about itself.
struct LogHeader {
  std::string path;
  bool gzip = false;
  long long file_bytes = 0;                     // size on disk (compressed size for gzip)
  std::map<std::string, std::string> metadata;  // leading "# key: value" lines
  std::vector<std::string> columns;             // header names ("#1".. without header)
  std::array<int, kNumFields> column_of{};      // 0-based column per field, -1 absent
  long long header_line = 0;                    // line number of the header, 0 if none
  bool Has(Field f) const { return column_of[static_cast<int>(f)] >= 0; }
};

class BinaryRows;

class LogReader {
 public:
  // Opens the file and parses metadata and header. Throws kIo when the file
  // cannot be read, kInput for an empty file, a missing header or required
  // column, or a file that is not text. A PX4 ULog file (detected by its
  // magic bytes) gives the rows of the topic instance mapping.ulog selects
  // (ingest/ulog_reader.h), an ArduPilot DataFlash file (detected by its
  // first message) those of the IMU instance mapping.dataflash_imu
  // (ingest/dataflash_reader.h); their errors name byte offsets, not lines.
  LogReader(const std::string& path, const LogReaderOptions& options);
  ~LogReader();
  LogReader(const LogReader&) = delete;
  LogReader& operator=(const LogReader&) = delete;

  const LogHeader& header() const { return header_; }

  // The next batch in file order (valid until the next call), or nullptr at
  // the end. Throws at the first bad line, after returning the rows before
  // it. After the last batch, throws kInput if the file had no data row.
  const RowBatch* Next();

  // Input bytes consumed so far (compressed bytes for gzip), for progress.
  long long BytesConsumed() const;

  // Throws kInput at `row` of `batch`, column of `field`. In a gzip log it
  // first decompresses the rest of the stream: when that is damaged, the
  // damage is the error thrown (it may have garbled the text before it),
  // naming this one. The same holds for the bad lines Next() throws.
  [[noreturn]] void ThrowAt(const RowBatch& batch, const LogRow& row, Field field,
                            const std::string& message, const std::string& hint) const;
  // Throws `e`, an input error in this log's text, or the damage of its
  // gzip stream after it (as ThrowAt).
  [[noreturn]] void ThrowError(Error e) const;
  // Source location of a row's field.
  SourceLocation Where(const RowBatch& batch, const LogRow& row, Field field) const;

  struct Impl;

 private:
  // `e`, an error in the log's text, or for a gzip log whose stream is
  // damaged after it, that damage (see ThrowAt). Stops the parse threads.
  Error DamageOr(Error e) const;
  // " at byte offset N" of a ULog or DataFlash file's row (the message),
  // else empty.
  std::string ByteOffsetText(const LogRow& row) const;
  // Sets the rows' t from their sample index (a log without a time column).
  void TimeFromRate(double rate, RowBatch* batch) const;

  LogHeader header_;
  std::unique_ptr<Impl> impl_;
  std::unique_ptr<BinaryRows> binary_;  // a ULog or DataFlash file: its rows instead of impl_'s
  long long rows_returned_ = 0;    // rows of the batches returned so far
  long long samples_skipped_ = 0;  // their skipped lines
};

// Parses one number exactly as the reader does (leading/trailing blanks
// allowed). False for junk, empty, NaN, Inf or out of range. Exposed for tests.
bool ParseNumberExact(std::string_view field, double* out);

}  // namespace chambercal::ingest
