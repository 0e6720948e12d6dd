// The datasheet's aging figure through the command line: a unit recorded
// three times in the calibration database (`db add`) gets the figure from
// `report --db`; a database that does not exist is an I/O error, not a new
// empty file.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::TempDir;

TEST(AgingReport, ThreeCalibrationsDrawTheAgingFigure) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  // Three calibrations of unit IMU-7 (three simulated sweeps: different
  // models, as the database keeps one record per model content).
  const std::string dates[] = {"2026-01-10", "2026-06-10", "2026-12-10"};
  for (int c = 0; c < 3; ++c) {
    const std::string cd = d + "/c" + std::to_string(c);
    std::filesystem::create_directories(cd);
    ASSERT_EQ(testing::OnePlateauSweep(cd, 3 + c, "--unit IMU-7", "").exit_code, 0);
    ASSERT_EQ(
        RunChambercal("thermal " + cd + "/fit.json --constant -o " + cd + "/model.json").exit_code,
        0);
    if (c == 0) {
      const CommandResult missing = RunChambercal(
          "report --no-pdf --plateaus " + cd + "/plateaus.json --fit " + cd + "/fit.json --model " +
          cd + "/model.json --db " + d + "/cal.db -o " + d + "/report");
      EXPECT_EQ(missing.exit_code, 4) << missing.err;
      EXPECT_NE(missing.err.find("does not exist"), std::string::npos) << missing.err;
      EXPECT_FALSE(std::filesystem::exists(d + "/cal.db"));
    }
    const CommandResult add = RunChambercal("db add " + cd + "/model.json --db " + d +
                                            "/cal.db --date " + dates[c]);
    ASSERT_EQ(add.exit_code, 0) << add.err;
  }
  const std::string cd = d + "/c2";
  const std::string report = "report --no-pdf --plateaus " + cd + "/plateaus.json --fit " + cd +
                             "/fit.json --model " + cd + "/model.json --db " + d + "/cal.db -o " +
                             d + "/report";
  const CommandResult r = RunChambercal(report);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(d + "/report/aging.png"));
  const std::string html = testing::Slurp(d + "/report/index.html");
  EXPECT_NE(html.find("Aging: each sensitivity and bias"), std::string::npos);
}

}  // namespace
}  // namespace chambercal
