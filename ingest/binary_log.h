// What the binary log readers (ulog_reader.h, dataflash_reader.h) share:
// the file read in chunks, little-endian loads, names from the file shown in
// messages, and one sensor's samples as LogReader batches.
#pragma once

#include <cstdint>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/error.h"
#include "ingest/log_reader.h"

namespace chambercal::ingest {

// A little-endian value at `p` (both formats are little-endian, as every
// target here).
template <typename T>
T LoadLe(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

// A name from the file in a message: at most 64 bytes (messages stay on one
// line).
std::string ShownName(std::string_view name);

// The file read in chunks: Ensure(n) makes n bytes at the cursor available.
// Holds one chunk, or one message when that is larger.
class ChunkedFile {
 public:
  // Throws kIo when the file cannot be opened.
  ChunkedFile(const std::string& path, size_t chunk);
  ~ChunkedFile();
  ChunkedFile(const ChunkedFile&) = delete;
  ChunkedFile& operator=(const ChunkedFile&) = delete;

  long long size() const { return size_; }
  long long offset() const { return buf_offset_ + static_cast<long long>(begin_); }
  long long consumed() const { return buf_offset_ + static_cast<long long>(end_); }
  const char* data() const { return buf_.get() + begin_; }
  size_t available() const { return end_ - begin_; }
  void Skip(size_t n) { begin_ += n; }

  // False when the file ends before n bytes (available() then holds what is
  // left). The buffer grows to n when smaller (n is at most one message).
  // Throws kIo when a read fails.
  bool Ensure(size_t n);
  // Moves the cursor to `offset` (>= the current one).
  void Seek(long long offset);

 private:
  std::string path_;
  int fd_ = -1;
  long long size_ = 0;
  std::unique_ptr<char[]> buf_;  // not cleared: only the bytes read are touched
  size_t capacity_ = 0;
  long long buf_offset_ = 0;  // file offset of buf_[0]
  size_t begin_ = 0, end_ = 0;
};

// A reader's Next(): `next` reads up to the next sample (true) or the end
// (false). With `stop_at_damage` an input error (damage) ends the stream
// and is kept in `damage` instead of thrown; false once ended.
template <typename Next>
bool NextOrDamage(Next&& next, bool stop_at_damage, bool* ended, std::optional<Error>* damage) {
  if (*ended) return false;
  try {
    if (next()) return true;
  } catch (const Error& e) {
    if (!stop_at_damage || e.kind() != ErrorKind::kInput) throw;
    *damage = e;
  }
  *ended = true;
  return false;
}

// True when the file at `path` starts with `magic` (false when it cannot be
// read: the caller's reader reports that).
bool FileStartsWith(const std::string& path, std::string_view magic);

// One sensor's samples of a binary log as LogReader batches (UlogRows,
// DataflashRows). With BadLines::kSkip the damage that ends the samples is
// listed as one skipped line (reason kDamaged) when `report_damage`; with
// kFail it throws after the rows before it were returned. A sample with a
// value that is not finite is a bad row (kNonFinite): skipped, or an error.
class BinaryRows {
 public:
  virtual ~BinaryRows();
  const RowBatch* Next();
  virtual long long BytesConsumed() const = 0;
  // Byte offset in the file of `row` of the current batch.
  long long OffsetOf(const LogRow& row) const { return base_ + row.offset; }

 protected:
  // One sample: its row (t, temp_c, v) and the byte offset of its message.
  struct Sample {
    LogRow row;
    long long offset = 0;
  };
  // `what` names a sample in messages ("sensor_accel", "IMU").
  BinaryRows(std::string path, std::string what, bool skip, bool report_damage);
  // Fills `header` for a binary log: path, size, no gzip, and `columns`
  // (field, name in the file) in order; metadata is the caller's.
  static void SetHeader(const std::string& path, long long file_bytes,
                        const std::vector<std::pair<Field, std::string>>& columns,
                        LogHeader* header);
  // The next sample; false at the end of the file or at damage (Damage()).
  virtual bool NextSample(Sample* s) = 0;
  virtual const std::optional<Error>& Damage() const = 0;

  std::optional<Sample> held_;  // read ahead: returned first

 private:
  void AddRow(const Sample& s);

  std::string path_, what_;
  bool skip_ = false, report_damage_ = true;
  bool finished_ = false;
  long long base_ = 0;  // file offset that the current batch's row offsets count from
  RowBatch batch_;
  std::optional<Error> pending_;  // damage to throw after the rows before it
};

}  // namespace chambercal::ingest
