// libFuzzer target: the ArduPilot DataFlash reader (ingest/dataflash_reader.h).
//
// The first input byte picks the IMU instance whose rows LogReader gives
// (byte % 4), the rest is the file. It is read as fuzz/binary_log_fuzz.h
// says (three sample reads, LogReader rows with BadLines::kFail and kSkip),
// with its properties, and:
//   - ScanDataflash's instances count the stopping read's samples;
//   - no sanitizer report.
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "fuzz/binary_log_fuzz.h"
#include "ingest/dataflash_reader.h"

using namespace chambercal;
using namespace chambercal::ingest;

namespace {

bool SameSample(const DataflashSample& a, const DataflashSample& b) {
  return a.instance == b.instance && a.time_us == b.time_us && a.offset == b.offset &&
         std::memcmp(a.accel.data(), b.accel.data(), sizeof(a.accel)) == 0 &&
         std::memcmp(a.gyro.data(), b.gyro.data(), sizeof(a.gyro)) == 0 &&
         a.has_temp == b.has_temp && std::memcmp(&a.temp_c, &b.temp_c, sizeof(double)) == 0;
}

bool Finite(const DataflashSample& s) {
  double sum = s.temp_c;
  for (int i = 0; i < 3; ++i) sum += s.accel[i] + s.gyro[i];
  return std::isfinite(sum);
}

bool IsRow(const LogRow& r, const DataflashSample& w) {
  return r.t == static_cast<double>(w.time_us) * 1e-6 && r.v[0] == w.accel[0] &&
         r.v[5] == w.gyro[2];
}

// The instance list counts the samples of the stopping read.
void CheckScan(const std::string& path, const fuzz::Samples<DataflashSample>& stopped) {
  DataflashReaderOptions stop;
  stop.stop_at_damage = true;
  DataflashScan scan;
  try {
    scan = ScanDataflash(path, stop);
  } catch (const Error& e) {
    fuzz::Fail(std::string("instance list fails where the stopping read does not: ") + e.what());
  }
  long long total = 0;
  for (const DataflashInstance& in : scan.instances) {
    long long n = 0;
    for (const DataflashSample& x : stopped.samples) n += x.instance == in.instance;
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

  const auto stopped =
      fuzz::ReadThreeWays<DataflashReader, DataflashSample, DataflashReaderOptions>(
          path, file_bytes, "damaged DataFlash log", SameSample);
  if (IsDataflashFile(path)) {
    CheckScan(path, stopped);
    const int instance = mode % 4;
    std::vector<const DataflashSample*> want;
    for (const DataflashSample& s : stopped.samples) {
      if (s.instance == instance) want.push_back(&s);
    }
    for (BadLines bad : {BadLines::kFail, BadLines::kSkip}) {
      LogReaderOptions o;
      o.mapping.dataflash_imu = instance;
      o.bad_lines = bad;
      fuzz::CheckRows(path, o, want, stopped, Finite, IsRow);
    }
  }
  ::close(fd);
  return 0;
}
