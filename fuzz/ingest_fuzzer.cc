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
//   - ingest again with --bad-rows skip (max 50): every failure is still a
//     one-line input error, and when the default (fail) run succeeded, the
//     skip run gives the same bytes (no line to skip, a cut last line aside,
//     which both drop);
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

// plateaus.json of the log at `path`, or "" after an input error (checked:
// one line, naming a file).
std::string IngestText(const ingest::IngestOptions& options, const std::string& path) {
  ingest::IngestStageSummary summary;
  try {
    return FormatPlateaus(ingest::Ingest(options, {path}, plan_path, &summary));
  } catch (const Error& e) {
    if (e.kind() != ErrorKind::kInput || e.where().file.empty()) {
      fuzz::Fail(std::string("ingest threw a non-input error: ") + e.what());
    }
    if (std::string(e.what()).find('\n') != std::string::npos) {
      fuzz::Fail(std::string("error message spans several lines: ") + e.what());
    }
  }
  return "";
}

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
  const std::string text = IngestText(options, path);
  ingest::IngestOptions skip = options;
  skip.bad_rows = ingest::BadLines::kSkip;
  skip.max_bad_rows = 50;
  const std::string skip_text = IngestText(skip, path);
  ::close(fd);
  if (!text.empty() && skip_text != text) {
    fuzz::Fail("--bad-rows skip changes the artifact of a log without bad lines");
  }
  for (const std::string* t : {&text, &skip_text}) {
    if (t->empty()) continue;
    try {
      if (FormatPlateaus(ParsePlateaus(*t, fuzz::kFuzzPath)) != *t) {
        fuzz::Fail("plateaus.json does not read back to the same text");
      }
    } catch (const Error& e) {
      fuzz::Fail(std::string("plateaus.json written by ingest does not read back: ") + e.what());
    }
  }
  return 0;
}
