#include "datasets/log_writer.h"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>

#include "core/error.h"

namespace chambercal {
namespace {

constexpr size_t kOutChunk = 1 << 18;

}  // namespace

LogFileWriter::LogFileWriter(const std::string& path, int gzip_level) : file_(path) {
  if (gzip_level < 0) return;
  if (gzip_level > 9) {
    throw Error(ErrorKind::kUsage, "gzip level must be 0..9", "pass --gzip-level 1..9");
  }
  gzip_ = true;
  // windowBits 15 + 16: gzip wrapper. deflate writes a minimal gzip header
  // (no name, mtime 0), so the output is deterministic.
  if (deflateInit2(&zs_, gzip_level, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK) {
    throw Error(ErrorKind::kInternal, "zlib deflateInit2 failed");
  }
  out_.resize(kOutChunk);
}

LogFileWriter::~LogFileWriter() {
  if (gzip_) deflateEnd(&zs_);
}

void LogFileWriter::Deflate(std::string_view bytes, int flush) {
  zs_.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data()));
  zs_.avail_in = static_cast<uInt>(bytes.size());
  do {
    zs_.next_out = out_.data();
    zs_.avail_out = static_cast<uInt>(out_.size());
    const int rc = deflate(&zs_, flush);
    if (rc == Z_STREAM_ERROR) throw Error(ErrorKind::kInternal, "zlib deflate failed");
    const size_t produced = out_.size() - zs_.avail_out;
    file_.Write(std::string_view(reinterpret_cast<const char*>(out_.data()), produced));
    file_bytes_ += static_cast<long long>(produced);
  } while (zs_.avail_out == 0);
}

void LogFileWriter::Write(std::string_view bytes) {
  text_bytes_ += static_cast<long long>(bytes.size());
  if (!gzip_) {
    file_.Write(bytes);
    file_bytes_ += static_cast<long long>(bytes.size());
    return;
  }
  // zlib counts avail_in in uInt; feed large inputs in pieces.
  constexpr size_t kMaxIn = 1u << 30;
  while (bytes.size() > kMaxIn) {
    Deflate(bytes.substr(0, kMaxIn), Z_NO_FLUSH);
    bytes.remove_prefix(kMaxIn);
  }
  Deflate(bytes, Z_NO_FLUSH);
}

void LogFileWriter::Commit() {
  if (gzip_) Deflate({}, Z_FINISH);
  file_.Commit();
}

char* AppendInt(char* p, long long v) { return std::to_chars(p, p + kMaxNumberChars, v).ptr; }

char* AppendShortest(char* p, double v) { return std::to_chars(p, p + kMaxNumberChars, v).ptr; }

char* AppendFixed(char* p, double v, int decimals) {
  static constexpr double kPow10[] = {1, 10, 100, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9};
  if (decimals < 0 || decimals > 9 || !(std::abs(v) * kPow10[decimals < 0 ? 0 : decimals] < 9e15)) {
    return AppendShortest(p, v);
  }
  long long n = std::llround(v * kPow10[decimals]);
  if (n < 0) {
    *p++ = '-';
    n = -n;
  }
  long long scale = 1;
  for (int i = 0; i < decimals; ++i) scale *= 10;
  p = AppendInt(p, n / scale);
  if (decimals > 0) {
    *p++ = '.';
    long long frac = n % scale;
    for (long long s = scale / 10; s > 0; s /= 10) {
      *p++ = static_cast<char>('0' + frac / s);
      frac %= s;
    }
  }
  return p;
}

}  // namespace chambercal
