// libFuzzer target: the whole ingest stage (ingest/ingest.h) on a fuzzed log
// with the default 27-pose plan and the shipped sensor profiles.
//
// Beyond the reader this reaches the row checks (time order, pose ids,
// saturation, temperature glitches), run statistics, plateau segmentation,
// the static-interval detector (logs without a pose column), Allan deviation
// and the artifact writer. Properties:
//   - a failure is a one-line kInput error naming a file (never kUsage: the
//     options are fixed, so a usage error would blame the user for the data;
//     never kNumerical or an internal error);
//   - a returned artifact formats (no NaN or Inf reaches plateaus.json) and
//     reads back to the same text;
//   - no sanitizer report.
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "core/artifacts.h"
#include "core/atomic_file.h"
#include "core/pose_plan.h"
#include "fuzz/fuzz_util.h"
#include "ingest/ingest.h"

using namespace chambercal;

namespace {

std::string plan_path;

void RemovePlan() { ::unlink(plan_path.c_str()); }

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  plan_path = "/tmp/chambercal-ingest-fuzzer-plan-" + std::to_string(::getpid()) + ".csv";
  WriteFileAtomic(plan_path, FormatPosePlan(DefaultPosePlan(100)));
  std::atexit(RemovePlan);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const int fd = ::memfd_create("chambercal-ingest-fuzz", MFD_CLOEXEC);
  if (fd < 0) fuzz::Fail("memfd_create failed");
  for (size_t done = 0; done < size;) {
    const ssize_t w = ::write(fd, data + done, size - done);
    if (w <= 0) fuzz::Fail("write to memfd failed");
    done += static_cast<size_t>(w);
  }
  const std::string path = "/proc/self/fd/" + std::to_string(fd);

  ingest::IngestOptions options;
  options.threads = 1;
  options.block_bytes = 4096;
  options.profiles_dir = CHAMBERCAL_PROFILES_DIR;
  ingest::IngestStageSummary summary;
  std::string text;
  try {
    const PlateausArtifact a = ingest::Ingest(options, {path}, plan_path, &summary);
    text = FormatPlateaus(a);
  } catch (const Error& e) {
    if (e.kind() != ErrorKind::kInput || e.where().file.empty()) {
      fuzz::Fail(std::string("ingest threw a non-input error: ") + e.what());
    }
    if (std::string(e.what()).find('\n') != std::string::npos) {
      fuzz::Fail(std::string("error message spans several lines: ") + e.what());
    }
  }
  ::close(fd);
  if (!text.empty()) {
    try {
      if (FormatPlateaus(ParsePlateaus(text, fuzz::kFuzzPath)) != text) {
        fuzz::Fail("plateaus.json does not read back to the same text");
      }
    } catch (const Error& e) {
      fuzz::Fail(std::string("plateaus.json written by ingest does not read back: ") + e.what());
    }
  }
  return 0;
}
