// What the fuzz targets of the binary log readers (ULog, DataFlash) share:
// each file is read as samples three ways (default chunk, the smallest
// chunk, stop_at_damage) and as LogReader rows, with the same properties:
//   - every failure is a kInput error naming the file on one line; damage
//     names a byte offset inside the file;
//   - the chunk size does not change the samples nor the error;
//   - stop_at_damage gives the same samples as the failing read before its
//     error, and holds that error as its damage;
//   - sample offsets increase and lie inside the file;
//   - the rows (either mode) are the selected samples, in order, with their
//     times and values; with kSkip a damaged file ends in one skipped line,
//     reason kDamaged, whose message is the damage's.
#pragma once

#include <string>
#include <vector>

#include "fuzz/fuzz_util.h"
#include "ingest/log_reader.h"

namespace chambercal::fuzz {

template <typename Sample>
struct Samples {
  std::vector<Sample> samples;
  std::string error;  // what() of the error or damage that ended the read
  std::string message;
};

// `damaged`: how the reader's damage messages start ("damaged ULog file").
inline void CheckDamage(const Error& e, const std::string& path, long long size,
                        const std::string& damaged) {
  CheckInputError(e, path);
  const std::string m = e.message();
  const size_t at = m.find("byte offset ");
  if (m.rfind(damaged, 0) != 0) return;  // not such a file, or a version it does not read
  if (at == std::string::npos) Fail("damage without a byte offset: " + m);
  const long long offset = std::stoll(m.substr(at + 12));
  if (offset < 0 || offset > size) Fail("damage offset outside the file: " + m);
}

template <typename Reader, typename Sample, typename Options>
Samples<Sample> ReadSamples(const std::string& path, long long size, const Options& o,
                            const std::string& damaged) {
  Samples<Sample> out;
  try {
    Reader reader(path, o);
    Sample s;
    while (reader.Next(&s)) {
      if (s.offset < 0 || s.offset >= size ||
          (!out.samples.empty() && s.offset <= out.samples.back().offset)) {
        Fail("sample offsets do not increase inside the file");
      }
      out.samples.push_back(s);
    }
    if (reader.damage()) {
      CheckDamage(*reader.damage(), path, size, damaged);
      out.error = reader.damage()->what();
      out.message = reader.damage()->message();
    }
  } catch (const Error& e) {
    CheckDamage(e, path, size, damaged);
    out.error = e.what();
    out.message = e.message();
  }
  return out;
}

// The three reads, checked against each other (`same` compares two
// samples); the stopping read's samples.
template <typename Reader, typename Sample, typename Options, typename Same>
Samples<Sample> ReadThreeWays(const std::string& path, long long size, const std::string& damaged,
                              Same same) {
  Options big, small, stop;
  small.chunk_bytes = 1;
  stop.stop_at_damage = true;
  const auto a = ReadSamples<Reader, Sample>(path, size, big, damaged);
  const auto b = ReadSamples<Reader, Sample>(path, size, small, damaged);
  auto c = ReadSamples<Reader, Sample>(path, size, stop, damaged);
  if (a.error != b.error || a.samples.size() != b.samples.size()) {
    Fail("the chunk size changes the result:\n  " + a.error + "\n  " + b.error);
  }
  if (c.error != a.error || c.samples.size() != a.samples.size()) {
    Fail("stop_at_damage changes the samples or the damage:\n  " + a.error + "\n  " + c.error);
  }
  for (size_t i = 0; i < a.samples.size(); ++i) {
    if (!same(a.samples[i], b.samples[i]) || !same(a.samples[i], c.samples[i])) {
      Fail("sample " + std::to_string(i) + " differs between the reads");
    }
  }
  return c;
}

// LogReader's rows with `options` against `want` (the selected samples of
// `all`, the stopping read): `finite(sample)` says whether a sample is a
// row (else skipped or thrown), `is_row(row, sample)` whether a row is it.
template <typename Sample, typename Finite, typename IsRow>
void CheckRows(const std::string& path, const ingest::LogReaderOptions& options,
               const std::vector<const Sample*>& want, const Samples<Sample>& all, Finite finite,
               IsRow is_row) {
  size_t i = 0, damaged = 0;
  try {
    ingest::LogReader reader(path, options);
    while (const ingest::RowBatch* b = reader.Next()) {
      for (const ingest::SkippedLine& s : b->skipped) {
        if (s.reason == ingest::BadLineReason::kDamaged) {
          ++damaged;
          if (s.message != all.message) Fail("skipped damage is not the damage");
        } else if (s.reason != ingest::BadLineReason::kNonFinite) {
          Fail("a binary log row skipped for another reason");
        }
      }
      for (const ingest::LogRow& r : b->rows) {
        while (i < want.size() && !finite(*want[i])) ++i;  // skipped (kSkip) or thrown (kFail)
        if (i >= want.size()) Fail("more rows than samples");
        if (!is_row(r, *want[i])) Fail("row " + std::to_string(i) + " is not its sample");
        ++i;
      }
    }
  } catch (const Error& e) {
    CheckInputError(e, path);
  }
  if (options.bad_lines == ingest::BadLines::kSkip && damaged > (all.error.empty() ? 0u : 1u)) {
    Fail("damage listed more than once, or without damage");
  }
}

}  // namespace chambercal::fuzz
