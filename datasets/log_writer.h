// Byte sinks for large text outputs: plain or gzip-compressed, both written
// through core/atomic_file.h (temporary file, fsync, rename).
#pragma once

#include <zlib.h>

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/atomic_file.h"

namespace chambercal {

class LogFileWriter {
 public:
  // gzip_level < 0: plain text; 0..9: gzip stream at that zlib level (zlib deflate with a gzip
  // wrapper: no file name, mtime 0, so the bytes depend only on the input).
  LogFileWriter(const std::string& path, int gzip_level);
  ~LogFileWriter();
  LogFileWriter(const LogFileWriter&) = delete;
  LogFileWriter& operator=(const LogFileWriter&) = delete;

  void Write(std::string_view bytes);
  // Finishes the stream and renames the file into place.
  void Commit();

  long long text_bytes() const { return text_bytes_; }
  long long file_bytes() const { return file_bytes_; }

 private:
  void Deflate(std::string_view bytes, int flush);

  AtomicFile file_;
  bool gzip_ = false;
  z_stream zs_{};
  std::vector<unsigned char> out_;
  long long text_bytes_ = 0;
  long long file_bytes_ = 0;
};

// Fast number formatting for CSV rows (std::to_chars; locale independent).
// Appends to `p` and returns the new end; the caller guarantees room
// (kMaxNumberChars per number).
inline constexpr int kMaxNumberChars = 32;
char* AppendInt(char* p, long long v);
// Shortest decimal that reads back to the same double.
char* AppendShortest(char* p, double v);
// `decimals` digits after the point (value rounded half away from zero);
// decimals < 0: AppendShortest.
char* AppendFixed(char* p, double v, int decimals);

}  // namespace chambercal
