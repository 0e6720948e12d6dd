// Sweeps recorded as a PX4 ULog and as an ArduPilot DataFlash log through
// the whole pipeline: ingest reads the device ids (and the DataFlash IMU
// instance), reference-free fit and thermal model them, and the exports
// carry them: `export --format px4 --plateaus` into TC_A<n>_ID / TC_G<n>_ID
// (several models: TC_A0..2 in one file), `export --format ardupilot
// --plateaus` into INS_TCAL<instance + 1> with the ids named.
#include <gtest/gtest.h>

#include <algorithm>
#include <sstream>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

// simulate `sim_args` -> ingest -> fit -> thermal in `dir`/`name`_*; the
// paths of its plateaus.json and model.json.
struct Calibrated {
  std::string plateaus, model;
};
Calibrated Calibrate(const std::string& dir, const std::string& name, const std::string& sim_args,
                     const std::string& log) {
  const std::string d = dir + "/" + name;
  const Calibrated out{d + "_plateaus.json", d + "_model.json"};
  const std::string steps[] = {
      "simulate --si --no-pose-column --no-chamber-column --plateaus=10,40 " + sim_args + " -o " +
          d + "_sim",
      "ingest " + d + "_sim/" + log + " -o " + out.plateaus,
      "fit " + out.plateaus + " --mode reference-free -o " + d + "_fit.json",
      // --joint: the reference-free refinement pairs the log's unlabelled
      // static intervals (pose -1) with the fit's residuals by index.
      "thermal " + d + "_fit.json --plateaus " + out.plateaus + " --joint -o " + out.model};
  for (const std::string& step : steps) {
    const CommandResult r = RunChambercal(step);
    EXPECT_EQ(r.exit_code, 0) << step << "\n" << r.err;
  }
  return out;
}

// The parameter lines of a PX4 file (no comments).
std::vector<std::string> Px4Lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line[0] != '#') out.push_back(line);
  }
  return out;
}

TEST(UlogPipeline, DeviceIdsReachThePx4Parameters) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  const Calibrated u = Calibrate(d, "u", "--format ulog --ulog-device-id 3670050", "log.ulg");
  const CommandResult e = RunChambercal("export " + u.model + " --format px4 --plateaus " +
                                        u.plateaus + " -o " + d + "/tc.params");
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const std::string params = testing::Slurp(d + "/tc.params");
  EXPECT_NE(params.find("TC_A0_ID\t3670050\t"), std::string::npos) << params;
  EXPECT_NE(params.find("TC_G0_ID\t3670050\t"), std::string::npos) << params;
  // An explicit id wins over the log's.
  const CommandResult r = RunChambercal("export " + u.model + " --format px4 --plateaus " +
                                        u.plateaus + " --px4-accel-id 7 -o " + d + "/b.params");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(testing::Slurp(d + "/b.params").find("TC_A0_ID\t7\t"), std::string::npos);
}

// A DataFlash log of IMU instance 1: INS_TCAL2 with INS_ACC2_ID / INS_GYR2_ID
// named; --ardupilot-instance wins over the log's instance.
TEST(DataflashPipeline, InstanceAndDeviceIdsReachTheArduPilotParameters) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  const Calibrated df = Calibrate(
      d, "df", "--format dataflash --dataflash-instance 1 --ulog-device-id 2752522", "log.bin");
  const std::string plateaus = testing::Slurp(df.plateaus);
  EXPECT_NE(plateaus.find("\"imu_instance\": 1"), std::string::npos);
  EXPECT_NE(plateaus.find("\"accel\": 2752522"), std::string::npos);
  const CommandResult e = RunChambercal("export " + df.model + " --format ardupilot --plateaus " +
                                        df.plateaus + " -o " + d + "/ap.parm");
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const std::string parm = testing::Slurp(d + "/ap.parm");
  EXPECT_NE(parm.find("\nINS_TCAL2_ENABLE,1\n"), std::string::npos) << parm;
  EXPECT_EQ(parm.find("INS_TCAL1_"), std::string::npos) << parm;
  EXPECT_NE(parm.find("# For the IMU with INS_ACC2_ID 2752522 and INS_GYR2_ID 2752522"),
            std::string::npos)
      << parm;
  // Without --plateaus, --ardupilot-instance 2: the same parameter lines,
  // no ids named.
  const CommandResult plain = RunChambercal(
      "export " + df.model + " --format ardupilot --ardupilot-instance 2 -o " + d + "/plain.parm");
  ASSERT_EQ(plain.exit_code, 0) << plain.err;
  const std::string plain_parm = testing::Slurp(d + "/plain.parm");
  EXPECT_EQ(plain_parm.find("# For the IMU"), std::string::npos);
  EXPECT_EQ(Px4Lines(plain_parm), Px4Lines(parm));
  const CommandResult given = RunChambercal(
      "export " + df.model + " --format ardupilot --ardupilot-instance 3 --plateaus " +
      df.plateaus + " -o " + d + "/given.parm");
  ASSERT_EQ(given.exit_code, 0) << given.err;
  const std::string given_parm = testing::Slurp(d + "/given.parm");
  EXPECT_NE(given_parm.find("\nINS_TCAL3_ENABLE,1\n"), std::string::npos);
  EXPECT_NE(given_parm.find("INS_ACC3_ID 2752522"), std::string::npos);
}

// Two units (a ULog and a DataFlash log) in one PX4 file: TC_A0 / TC_G0 and
// TC_A1 / TC_G1 with their ids, each exactly as the one-model export of that
// instance writes it, and each enable once.
TEST(DataflashPipeline, SeveralModelsInOnePx4File) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  const Calibrated u = Calibrate(d, "u", "--format ulog --ulog-device-id 3670050", "log.ulg");
  const Calibrated df =
      Calibrate(d, "df", "--seed 2 --format dataflash --ulog-device-id 2752522", "log.bin");
  const CommandResult e =
      RunChambercal("export " + u.model + " " + df.model + " --format px4 --plateaus " +
                    u.plateaus + " --plateaus " + df.plateaus + " -o " + d + "/tc.params");
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const std::string both = testing::Slurp(d + "/tc.params");
  EXPECT_NE(both.find("TC_A0_ID\t3670050\t"), std::string::npos) << both;
  EXPECT_NE(both.find("TC_G1_ID\t2752522\t"), std::string::npos) << both;
  ASSERT_EQ(RunChambercal("export " + u.model + " --format px4 --plateaus " + u.plateaus + " -o " +
                          d + "/a.params")
                .exit_code,
            0);
  ASSERT_EQ(RunChambercal("export " + df.model + " --format px4 --px4-instance 1 --plateaus " +
                          df.plateaus + " -o " + d + "/b.params")
                .exit_code,
            0);
  // The union of the two files' parameter lines, each once, sorted by name.
  std::vector<std::string> expected = Px4Lines(testing::Slurp(d + "/a.params"));
  for (const std::string& line : Px4Lines(testing::Slurp(d + "/b.params"))) {
    if (std::find(expected.begin(), expected.end(), line) == expected.end()) {
      expected.push_back(line);
    }
  }
  const auto name = [](const std::string& line) { return line.substr(4, line.find('\t', 4) - 4); };
  std::sort(expected.begin(), expected.end(),
            [&](const std::string& a, const std::string& b) { return name(a) < name(b); });
  EXPECT_EQ(Px4Lines(both), expected);
  // One plateaus file for two models is a usage error.
  const CommandResult bad =
      RunChambercal("export " + u.model + " " + df.model + " --format px4 --plateaus " +
                    u.plateaus + " -o " + d + "/bad.params");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("one --plateaus per model"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace chambercal
