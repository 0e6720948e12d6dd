// A sweep recorded as a PX4 ULog through the whole pipeline: ingest reads the
// device id, reference-free fit and thermal model it, and `export --format
// px4 --plateaus` writes the id into TC_A0_ID / TC_G0_ID.
#include <gtest/gtest.h>

#include <string>

#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

TEST(UlogPipeline, DeviceIdsReachThePx4Parameters) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  const std::string steps[] = {
      "simulate --format ulog --si --no-pose-column --no-chamber-column --ulog-device-id "
      "3670050 --plateaus=10,40 -o " +
          d + "/sim",
      "ingest " + d + "/sim/log.ulg -o " + d + "/plateaus.json",
      "fit " + d + "/plateaus.json --mode reference-free -o " + d + "/fit.json",
      // --joint: the reference-free refinement pairs the log's unlabelled
      // static intervals (pose -1) with the fit's residuals by index.
      "thermal " + d + "/fit.json --plateaus " + d + "/plateaus.json --joint -o " + d +
          "/model.json",
      "export " + d + "/model.json --format px4 --plateaus " + d + "/plateaus.json -o " + d +
          "/tc.params"};
  for (const std::string& step : steps) {
    const CommandResult r = RunChambercal(step);
    ASSERT_EQ(r.exit_code, 0) << step << "\n" << r.err;
  }
  const std::string params = testing::Slurp(d + "/tc.params");
  EXPECT_NE(params.find("TC_A0_ID\t3670050\t"), std::string::npos) << params;
  EXPECT_NE(params.find("TC_G0_ID\t3670050\t"), std::string::npos) << params;
  // An explicit id wins over the log's.
  const CommandResult r = RunChambercal("export " + d + "/model.json --format px4 --plateaus " +
                                        d + "/plateaus.json --px4-accel-id 7 -o " + d + "/b.params");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(testing::Slurp(d + "/b.params").find("TC_A0_ID\t7\t"), std::string::npos);
}

}  // namespace
}  // namespace chambercal
