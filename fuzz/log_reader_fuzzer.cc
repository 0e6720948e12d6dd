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
//   - read again with BadLines::kSkip (both ways), the two skip reads agree
//     the same way, their skipped lines included (line, column, reason,
//     message); the rows of the fail read are the first rows of the skip
//     read, and when the fail read had no error the skip read has the same
//     rows and skipped lines (a cut-short last line only); skipped lines
//     are never rows nor long lines, and come in file order;
//   - no sanitizer report.
#include <unistd.h>

#include <algorithm>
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
  std::vector<long long> skipped_lines;  // absolute line of each skipped line
  std::vector<std::string> skipped;      // "column reason message" of each
};

Outcome ReadAll(const std::string& path, const LogReaderOptions& options) {
  Outcome out;
  try {
    LogReader reader(path, options);
    while (const RowBatch* batch = reader.Next()) {
      for (const SkippedLine& s : batch->skipped) {
        const long long line = batch->first_line + s.line_in_block;
        if (s.reason == BadLineReason::kLongLine) fuzz::Fail("a long line was skipped");
        if (!out.skipped_lines.empty() && line <= out.skipped_lines.back()) {
          fuzz::Fail("skipped lines out of order");
        }
        if (s.rows_before > batch->rows.size() ||
            (s.rows_before > 0 &&
             batch->rows[s.rows_before - 1].line_in_block >= s.line_in_block) ||
            (s.rows_before < batch->rows.size() &&
             batch->rows[s.rows_before].line_in_block <= s.line_in_block)) {
          fuzz::Fail("a skipped line is not between the rows around it");
        }
        out.skipped_lines.push_back(line);
        out.skipped.push_back(std::to_string(s.column) + " " + BadLineReasonName(s.reason) + " " +
                              s.message);
      }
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

// Both reads of a file gave the same result.
void ExpectSame(const Outcome& x, const Outcome& y, const std::string& what) {
  if (x.error != y.error) {
    fuzz::Fail(what + "block size / threads / parser change the error:\n  " + x.error + "\n  " +
               y.error);
  }
  if (x.rows.size() != y.rows.size()) {
    fuzz::Fail(what + "block size / threads / parser change the row count");
  }
  for (size_t i = 0; i < x.rows.size(); ++i) {
    if (!SameRow(x.rows[i], y.rows[i]) || x.lines[i] != y.lines[i]) {
      fuzz::Fail(what + "block size / threads / parser change row " + std::to_string(i));
    }
  }
  if (x.skipped_lines != y.skipped_lines || x.skipped != y.skipped) {
    fuzz::Fail(what + "block size / threads / parser change the skipped lines");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  const int fd = fuzz::MemoryFile(data + 1, size - 1);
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

  LogReaderOptions sa = a, sb = b;
  sa.bad_lines = sb.bad_lines = BadLines::kSkip;
  const Outcome ra = ReadAll(path, a);
  const Outcome rb = ReadAll(path, b);
  const Outcome rsa = ReadAll(path, sa);
  const Outcome rsb = ReadAll(path, sb);
  ::close(fd);

  ExpectSame(ra, rb, "");
  ExpectSame(rsa, rsb, "skip: ");
  // The fail read's rows start the skip read's.
  if (ra.rows.size() > rsa.rows.size()) fuzz::Fail("skip read fewer rows than fail");
  for (size_t i = 0; i < ra.rows.size(); ++i) {
    if (!SameRow(ra.rows[i], rsa.rows[i]) || ra.lines[i] != rsa.lines[i]) {
      fuzz::Fail("skip changes row " + std::to_string(i) + " of the fail read");
    }
  }
  if (ra.error.empty()) ExpectSame(ra, rsa, "fail without error vs skip: ");
  for (long long line : rsa.skipped_lines) {
    if (std::binary_search(rsa.lines.begin(), rsa.lines.end(), line)) {
      fuzz::Fail("a skipped line is also a row");
    }
  }
  return 0;
}
