// libFuzzer target: the PX4 ULog reader (ingest/ulog_reader.h).
//
// The first input byte picks the rows LogReader gives (topic byte % 3:
// sensor_accel, sensor_gyro, sensor_combined; multi_id (byte >> 2) % 4),
// the rest is the file. It is read as fuzz/binary_log_fuzz.h says (three
// sample reads, LogReader rows with BadLines::kFail and kSkip), with its
// properties, and:
//   - ScanUlog's instances count the stopping read's samples;
//   - no sanitizer report.
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "fuzz/binary_log_fuzz.h"
#include "ingest/ulog_reader.h"

using namespace chambercal;
using namespace chambercal::ingest;

namespace {

bool SameSample(const UlogSample& a, const UlogSample& b) {
  return a.topic == b.topic && a.multi_id == b.multi_id && a.timestamp_us == b.timestamp_us &&
         a.sample_us == b.sample_us && a.offset == b.offset && a.device_id == b.device_id &&
         std::memcmp(a.xyz.data(), b.xyz.data(), sizeof(a.xyz)) == 0 &&
         std::memcmp(a.gyro.data(), b.gyro.data(), sizeof(a.gyro)) == 0 &&
         a.has_temp == b.has_temp && std::memcmp(&a.temp_c, &b.temp_c, sizeof(double)) == 0;
}

bool Finite(const UlogSample& s) {
  return std::isfinite(s.xyz[0] + s.xyz[1] + s.xyz[2] + s.gyro[0] + s.gyro[1] + s.gyro[2] +
                       s.temp_c);
}

bool IsRow(const LogRow& r, const UlogSample& w) {
  const double first = w.topic == UlogTopic::kGyro ? r.v[3] : r.v[0];
  return r.t == static_cast<double>(w.sample_us) * 1e-6 && first == w.xyz[0];
}

// The instance list counts the samples of the stopping read (or fails as
// it: a version or flags it does not read).
void CheckScan(const std::string& path, const fuzz::Samples<UlogSample>& stopped) {
  UlogReaderOptions stop;
  stop.stop_at_damage = true;
  UlogScan scan;
  try {
    scan = ScanUlog(path, stop);
  } catch (const Error& e) {
    if (e.what() != stopped.error || !stopped.samples.empty()) {
      fuzz::Fail("instance list fails otherwise");
    }
  }
  long long total = 0;
  for (const UlogInstance& in : scan.instances) {
    long long n = 0;
    for (const UlogSample& x : stopped.samples)
      n += x.topic == in.topic && x.multi_id == in.multi_id;
    if (n != in.samples || n == 0) fuzz::Fail("instance list disagrees with the samples");
    total += n;
  }
  if (total != static_cast<long long>(stopped.samples.size())) {
    fuzz::Fail("instance list misses samples");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  const int fd = fuzz::MemoryFile(data + 1, size - 1);
  const std::string path = "/proc/self/fd/" + std::to_string(fd);
  const long long file_bytes = static_cast<long long>(size) - 1;

  const auto stopped = fuzz::ReadThreeWays<UlogReader, UlogSample, UlogReaderOptions>(
      path, file_bytes, "damaged ULog file", SameSample);
  if (IsUlogFile(path)) {
    CheckScan(path, stopped);
    UlogSelection select;
    select.topic = static_cast<UlogTopic>(mode % 3);
    select.multi_id = (mode >> 2) % 4;
    std::vector<const UlogSample*> want;
    for (const UlogSample& s : stopped.samples) {
      if (s.topic == select.topic && s.multi_id == select.multi_id) want.push_back(&s);
    }
    for (BadLines bad : {BadLines::kFail, BadLines::kSkip}) {
      LogReaderOptions o;
      o.mapping.ulog = select;
      o.bad_lines = bad;
      fuzz::CheckRows(path, o, want, stopped, Finite, IsRow);
    }
  }
  ::close(fd);
  return 0;
}
