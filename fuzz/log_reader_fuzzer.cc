// libFuzzer target: the log reader (ingest/log_reader.h).
//
// The first input byte picks the column layout, the rest is the file:
//   byte % 4 == 0  chambercal log v1 (header, comma separated)
//   byte % 4 == 1  imu_tk accelerometer file (headerless whitespace `t x y z`)
//   byte % 4 == 2  log v1 without a time column, t from a 100 Hz rate
//   byte % 4 == 3  log v1 header names with whitespace-separated columns
//   for 0 and 2, (byte >> 2) % 4 picks the delimiter: ',', tab, ';', ','
//   byte >= 0xf0   the second read uses two parser threads (1 input in 16:
//                  starting threads costs ten times a small parse)
// The file is read twice: with 8 kB blocks on the calling thread and the
// portable parser (the reference), and with the smallest block (4096 bytes,
// so inputs of a few kB cross block boundaries) and the fastest parser the CPU
// has (ingest/parse_block.h), on two parser threads when asked. Properties:
//   - every failure is a kInput error naming the file on one line (a damaged
//     or truncated gzip stream included);
//   - both reads return the same rows (every value, pose and absolute line
//     number) and fail with the same message: neither the block size, the
//     thread count nor the parser changes the result;
//   - no sanitizer report.
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "fuzz/fuzz_util.h"
#include "ingest/log_reader.h"

using namespace chambercal;
using namespace chambercal::ingest;

namespace {

struct Outcome {
  std::vector<LogRow> rows;
  std::vector<long long> lines;  // absolute 1-based line of each row
  std::string error;             // what() of the error that ended the read, or ""
};

Outcome ReadAll(const std::string& path, const LogReaderOptions& options) {
  Outcome out;
  try {
    LogReader reader(path, options);
    while (const RowBatch* batch = reader.Next()) {
      for (const LogRow& row : batch->rows) {
        out.rows.push_back(row);
        out.lines.push_back(batch->first_line + row.line_in_block);
        const SourceLocation where = reader.Where(*batch, row, Field::kAx);
        if (where.file != path || where.line != out.lines.back()) {
          fuzz::Fail("Where() disagrees with the row's line");
        }
      }
    }
  } catch (const Error& e) {
    fuzz::CheckInputError(e, path);
    out.error = e.what();
  }
  return out;
}

bool SameRow(const LogRow& a, const LogRow& b) {
  // Bitwise: the same text must parse to the same double (NaN cannot occur).
  return std::memcmp(&a.t, &b.t, sizeof(double)) == 0 &&
         std::memcmp(&a.temp_c, &b.temp_c, sizeof(double)) == 0 &&
         std::memcmp(&a.chamber_c, &b.chamber_c, sizeof(double)) == 0 &&
         std::memcmp(a.v.data(), b.v.data(), sizeof(double) * 6) == 0 && a.pose == b.pose;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  // The reader takes a path: an anonymous in-memory file avoids the disk.
  const int fd = ::memfd_create("chambercal-fuzz", MFD_CLOEXEC);
  if (fd < 0) fuzz::Fail("memfd_create failed");
  size_t done = 1;
  while (done < size) {
    const ssize_t w = ::write(fd, data + done, size - done);
    if (w <= 0) fuzz::Fail("write to memfd failed");
    done += static_cast<size_t>(w);
  }
  const std::string path = "/proc/self/fd/" + std::to_string(fd);

  LogReaderOptions a;
  const char kDelimiters[] = {',', '\t', ';', ','};
  switch (mode % 4) {
    case 0:
      a.mapping = ColumnMapping::ChambercalV1();
      a.mapping.delimiter = kDelimiters[(mode >> 2) % 4];
      break;
    case 1:
      a.mapping = ColumnMapping::ImuTk(Field::kAx);
      break;
    case 2:
      a.mapping = ColumnMapping::ChambercalV1();
      a.mapping.delimiter = kDelimiters[(mode >> 2) % 4];
      a.mapping.source[static_cast<int>(Field::kT)] = "-";
      a.mapping.rate_hz = 100;
      break;
    case 3:
      a.mapping = ColumnMapping::ChambercalV1();
      a.mapping.delimiter = ' ';
      break;
  }
  a.threads = 1;
  a.block_bytes = 1 << 13;
  a.portable_parser = true;
  LogReaderOptions b = a;
  b.block_bytes = 4096;
  b.portable_parser = false;
  b.threads = mode >= 0xf0 ? 2 : 1;

  const Outcome ra = ReadAll(path, a);
  const Outcome rb = ReadAll(path, b);
  ::close(fd);

  if (ra.error != rb.error) {
    fuzz::Fail("block size / threads / parser change the error:\n  " + ra.error + "\n  " + rb.error);
  }
  if (ra.rows.size() != rb.rows.size()) fuzz::Fail("block size / threads / parser change the row count");
  for (size_t i = 0; i < ra.rows.size(); ++i) {
    if (!SameRow(ra.rows[i], rb.rows[i]) || ra.lines[i] != rb.lines[i]) {
      fuzz::Fail("block size / threads / parser change row " + std::to_string(i));
    }
  }
  return 0;
}
