// libFuzzer target: the pose plan reader (core/pose_plan.h).
//
// Properties: ParsePosePlan returns a valid plan (non-empty, unique
// non-negative ids, unit up vectors, finite rates) or throws kInput naming the
// file; a returned plan survives FormatPosePlan -> ParsePosePlan unchanged
// (same ids, and vectors equal to round-trip precision).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <set>
#include <string>

#include "core/pose_plan.h"
#include "fuzz/fuzz_util.h"

using namespace chambercal;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  PosePlan plan;
  try {
    plan = ParsePosePlan(text, fuzz::kFuzzPath);
  } catch (const Error& e) {
    fuzz::CheckInputError(e);
    return 0;
  }
  if (plan.poses.empty()) fuzz::Fail("empty plan accepted");
  std::set<int> ids;
  for (const Pose& p : plan.poses) {
    if (p.id < 0) fuzz::Fail("negative pose id accepted");
    if (!ids.insert(p.id).second) fuzz::Fail("duplicate pose id accepted");
    if (!p.up.allFinite() || !p.rate_dps.allFinite()) fuzz::Fail("non-finite pose accepted");
    if (std::abs(p.up.norm() - 1.0) > 1e-12) fuzz::Fail("up vector not normalised");
  }
  PosePlan again;
  try {
    again = ParsePosePlan(FormatPosePlan(plan), fuzz::kFuzzPath);
  } catch (const Error& e) {
    fuzz::Fail(std::string("formatted plan does not read back: ") + e.what());
  }
  if (again.poses.size() != plan.poses.size()) fuzz::Fail("round trip changed the pose count");
  for (size_t i = 0; i < plan.poses.size(); ++i) {
    if (again.poses[i].id != plan.poses[i].id) fuzz::Fail("round trip changed an id");
    // FormatDouble is exact; the reader renormalises up, which may move it by
    // an ulp or two.
    if ((again.poses[i].up - plan.poses[i].up).norm() > 1e-15) fuzz::Fail("round trip moved up");
    if (again.poses[i].rate_dps != plan.poses[i].rate_dps) fuzz::Fail("round trip changed a rate");
  }
  return 0;
}
