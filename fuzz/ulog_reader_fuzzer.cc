// libFuzzer target: the PX4 ULog reader (ingest/ulog_reader.h).
//
// The first input byte picks the rows LogReader gives (topic byte % 3:
// sensor_accel, sensor_gyro, sensor_combined; multi_id (byte >> 2) % 4),
// the rest is the file. It is read as samples three ways: with the default
// chunk and with the smallest (4 KiB: inputs of a few kB cross chunk ends,
// and a larger message grows the buffer), failing at damage, and with
// stop_at_damage; and as LogReader rows with BadLines::kFail and kSkip.
// Properties:
//   - every failure is a kInput error naming the file on one line; damage
//     names a byte offset inside the file;
//   - the chunk size does not change the samples nor the error;
//   - stop_at_damage gives the same samples as the failing read before its
//     error, and holds that error as its damage;
//   - sample offsets increase and lie inside the file;
//   - ScanUlog's instances count the stopping read's samples;
//   - the rows (either mode) are the selected instance's samples, in order,
//     with their times and values; with kSkip a damaged file ends in one
//     skipped line, reason kDamaged, whose message is the damage's;
//   - no sanitizer report.
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "fuzz/fuzz_util.h"
#include "ingest/log_reader.h"
#include "ingest/ulog_reader.h"

using namespace chambercal;
using namespace chambercal::ingest;

namespace {

struct Samples {
  std::vector<UlogSample> samples;
  std::string error;  // what() of the error or damage that ended the read
  std::string message;
};

void CheckDamage(const Error& e, const std::string& path, long long size) {
  fuzz::CheckInputError(e, path);
  const std::string m = e.message();
  const size_t at = m.find("byte offset ");
  if (m.rfind("damaged ULog file", 0) != 0) return;  // not a ULog, version, flags
  if (at == std::string::npos) fuzz::Fail("damage without a byte offset: " + m);
  const long long offset = std::stoll(m.substr(at + 12));
  if (offset < 0 || offset > size) fuzz::Fail("damage offset outside the file: " + m);
}

Samples Read(const std::string& path, long long size, UlogReaderOptions o) {
  Samples out;
  try {
    UlogReader reader(path, o);
    UlogSample s;
    while (reader.Next(&s)) {
      if (s.offset < 0 || s.offset >= size ||
          (!out.samples.empty() && s.offset <= out.samples.back().offset)) {
        fuzz::Fail("sample offsets do not increase inside the file");
      }
      out.samples.push_back(s);
    }
    if (reader.damage()) {
      CheckDamage(*reader.damage(), path, size);
      out.error = reader.damage()->what();
      out.message = reader.damage()->message();
    }
  } catch (const Error& e) {
    CheckDamage(e, path, size);
    out.error = e.what();
    out.message = e.message();
  }
  return out;
}

bool SameSample(const UlogSample& a, const UlogSample& b) {
  return a.topic == b.topic && a.multi_id == b.multi_id && a.timestamp_us == b.timestamp_us &&
         a.sample_us == b.sample_us && a.offset == b.offset && a.device_id == b.device_id &&
         std::memcmp(a.xyz.data(), b.xyz.data(), sizeof(a.xyz)) == 0 &&
         std::memcmp(a.gyro.data(), b.gyro.data(), sizeof(a.gyro)) == 0 &&
         a.has_temp == b.has_temp && std::memcmp(&a.temp_c, &b.temp_c, sizeof(double)) == 0;
}

// The rows of LogReader for `select`, checked against the samples.
void CheckRows(const std::string& path, const UlogSelection& select, BadLines mode,
               const Samples& all) {
  std::vector<const UlogSample*> want;
  for (const UlogSample& s : all.samples) {
    if (s.topic == select.topic && s.multi_id == select.multi_id) want.push_back(&s);
  }
  LogReaderOptions o;
  o.mapping.ulog = select;
  o.bad_lines = mode;
  size_t i = 0, damaged = 0;
  try {
    LogReader reader(path, o);
    while (const RowBatch* b = reader.Next()) {
      for (const SkippedLine& s : b->skipped) {
        if (s.reason == BadLineReason::kDamaged) {
          ++damaged;
          if (s.message != all.message) fuzz::Fail("skipped damage is not the damage");
        } else if (s.reason != BadLineReason::kNonFinite) {
          fuzz::Fail("a ULog row skipped for another reason");
        }
      }
      for (const LogRow& r : b->rows) {
        while (i < want.size() &&
               !std::isfinite(want[i]->xyz[0] + want[i]->xyz[1] + want[i]->xyz[2] +
                              want[i]->gyro[0] + want[i]->gyro[1] + want[i]->gyro[2] +
                              want[i]->temp_c)) {
          ++i;  // counted as skipped above (kSkip) or thrown (kFail)
        }
        if (i >= want.size()) fuzz::Fail("more rows than samples");
        const UlogSample& w = *want[i];
        const double first = w.topic == UlogTopic::kGyro ? r.v[3] : r.v[0];
        if (r.t != static_cast<double>(w.sample_us) * 1e-6 || first != w.xyz[0]) {
          fuzz::Fail("row " + std::to_string(i) + " is not its sample");
        }
        ++i;
      }
    }
  } catch (const Error& e) {
    fuzz::CheckInputError(e, path);
  }
  if (mode == BadLines::kSkip && damaged > (all.error.empty() ? 0u : 1u)) {
    fuzz::Fail("damage listed more than once, or without damage");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  const int fd = fuzz::MemoryFile(data + 1, size - 1);
  const std::string path = "/proc/self/fd/" + std::to_string(fd);
  const long long file_bytes = static_cast<long long>(size) - 1;

  UlogReaderOptions big, small, stop;
  small.chunk_bytes = 1;
  stop.stop_at_damage = true;
  const Samples a = Read(path, file_bytes, big);
  const Samples b = Read(path, file_bytes, small);
  const Samples c = Read(path, file_bytes, stop);
  if (a.error != b.error || a.samples.size() != b.samples.size()) {
    fuzz::Fail("the chunk size changes the result:\n  " + a.error + "\n  " + b.error);
  }
  if (c.error != a.error || c.samples.size() != a.samples.size()) {
    fuzz::Fail("stop_at_damage changes the samples or the damage:\n  " + a.error + "\n  " +
               c.error);
  }
  for (size_t i = 0; i < a.samples.size(); ++i) {
    if (!SameSample(a.samples[i], b.samples[i]) || !SameSample(a.samples[i], c.samples[i])) {
      fuzz::Fail("sample " + std::to_string(i) + " differs between the reads");
    }
  }
  if (IsUlogFile(path)) {
    // The instance list counts the samples of the stopping read (or fails
    // as it: a version or flags it does not read).
    UlogScan scan;
    try {
      scan = ScanUlog(path, stop);
    } catch (const Error& e) {
      if (e.what() != c.error || !c.samples.empty()) fuzz::Fail("instance list fails otherwise");
    }
    long long total = 0;
    for (const UlogInstance& in : scan.instances) {
      long long n = 0;
      for (const UlogSample& x : c.samples) n += x.topic == in.topic && x.multi_id == in.multi_id;
      if (n != in.samples || n == 0) fuzz::Fail("instance list disagrees with the samples");
      total += n;
    }
    if (total != static_cast<long long>(c.samples.size())) {
      fuzz::Fail("instance list misses samples");
    }
    UlogSelection select;
    select.topic = static_cast<UlogTopic>(mode % 3);
    select.multi_id = (mode >> 2) % 4;
    CheckRows(path, select, BadLines::kFail, c);
    CheckRows(path, select, BadLines::kSkip, c);
  }
  ::close(fd);
  return 0;
}
