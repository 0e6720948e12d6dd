// Ipopt reads ./ipopt.opt by default. A stray one in the directory chambercal
// runs in must change neither its results nor what it prints.
#include <unistd.h>

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "fit/least_squares.h"

namespace chambercal {
namespace {

namespace fs = std::filesystem;

// Changes into a fresh directory holding `opt_text` as ipopt.opt; back on
// destruction.
class StrayOptionsFile {
 public:
  explicit StrayOptionsFile(const std::string& opt_text)
      : old_cwd_(fs::current_path()),
        dir_(fs::path(testing::TempDir()) / ("ipopt_opt_" + std::to_string(::getpid()))) {
    fs::create_directories(dir_);
    std::ofstream(dir_ / "ipopt.opt") << opt_text;
    fs::current_path(dir_);
  }
  ~StrayOptionsFile() {
    fs::current_path(old_cwd_);
    fs::remove_all(dir_);
  }

 private:
  fs::path old_cwd_, dir_;
};

// min 1/2 ((x0 - 3)^2 + (x1 + 1)^2) from 0: Ipopt needs at least one iteration.
LeastSquaresProblem ShiftProblem() {
  LeastSquaresProblem p;
  p.num_params = 2;
  p.num_residuals = 2;
  p.jac_rows = {0, 1};
  p.jac_cols = {0, 1};
  p.evaluate = [](const double* x, double* r, double* jac) {
    r[0] = x[0] - 3;
    r[1] = x[1] + 1;
    if (jac != nullptr) jac[0] = jac[1] = 1;
    return true;
  };
  return p;
}

TEST(IpoptOptionsFile, StrayIpoptOptInWorkingDirectoryIsIgnored) {
  // Read, these would stop Ipopt before its first iteration and make it print
  // its banner and iteration log on stdout.
  const StrayOptionsFile stray("max_iter 0\nprint_level 5\nsb no\n");
  std::vector<double> x = {0, 0};
  testing::internal::CaptureStdout();
  const SolverSummary s = SolveLeastSquares(SolverOptions{}, ShiftProblem(), &x);
  const std::string printed = testing::internal::GetCapturedStdout();
  EXPECT_EQ(s.termination, SolverTermination::kConverged) << s.BriefReport();
  EXPECT_GT(s.iterations, 0);
  EXPECT_NEAR(x[0], 3, 1e-9);
  EXPECT_NEAR(x[1], -1, 1e-9);
  EXPECT_EQ(printed, "");
}

}  // namespace
}  // namespace chambercal
