// libFuzzer targets: the JSON artifact readers (core/artifacts.h). One source,
// compiled once per artifact kind with CHAMBERCAL_FUZZ_ARTIFACT set to
// 1 plateaus, 2 fit, 3 model, 4 truth.
//
// Properties: Parse* returns a value or throws kInput naming the file (never
// another exception, never a sanitizer report); a parsed artifact formats
// without error (no non-finite number can enter through the reader) and its
// text is a fixed point: Format(Parse(Format(x))) == Format(x) byte for byte.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/artifacts.h"
#include "fuzz/fuzz_util.h"

using namespace chambercal;

namespace {

#if CHAMBERCAL_FUZZ_ARTIFACT == 1
PlateausArtifact Parse(const std::string& t) { return ParsePlateaus(t, fuzz::kFuzzPath); }
std::string Format(const PlateausArtifact& a) { return FormatPlateaus(a); }
#elif CHAMBERCAL_FUZZ_ARTIFACT == 2
FitArtifact Parse(const std::string& t) { return ParseFit(t, fuzz::kFuzzPath); }
std::string Format(const FitArtifact& a) { return FormatFit(a); }
#elif CHAMBERCAL_FUZZ_ARTIFACT == 3
ThermalModel Parse(const std::string& t) { return ParseModel(t, fuzz::kFuzzPath); }
std::string Format(const ThermalModel& a) { return FormatModel(a); }
#elif CHAMBERCAL_FUZZ_ARTIFACT == 4
TruthArtifact Parse(const std::string& t) { return ParseTruth(t, fuzz::kFuzzPath); }
std::string Format(const TruthArtifact& a) { return FormatTruth(a); }
#else
#error "CHAMBERCAL_FUZZ_ARTIFACT must be 1..4"
#endif

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::string first;
  try {
    first = Format(Parse(text));
  } catch (const Error& e) {
    fuzz::CheckInputError(e);
    return 0;
  }
  std::string second;
  try {
    second = Format(Parse(first));
  } catch (const Error& e) {
    fuzz::Fail(std::string("formatted artifact does not read back: ") + e.what());
  }
  if (first != second) fuzz::Fail("Format(Parse(Format(x))) != Format(x)");
  return 0;
}
