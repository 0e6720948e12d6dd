// Determinism: the same inputs give byte-identical artifacts, across repeated
// runs and whatever the number of parser threads and the read block size of
// ingest (--threads, --block-mib: with 4 KiB blocks even a small log is cut
// into thousands of blocks that the worker threads parse out of order).
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <memory>

#include "tests/hardening_util.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::RunChambercal;
using testing::Slurp;
using testing::TempDir;

namespace fs = std::filesystem;

const char kSimulate[] = "simulate --plateaus=-10,40 --hold-s 2 --noise-interval-s 5";

class Determinism : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    base_ = testing::SharedFixture("determinism", {std::string(kSimulate) + " -o {dir}/sim"},
                                   &setup_error_);
  }
  void SetUp() override {
    if (!setup_error_.empty()) GTEST_FAIL() << setup_error_;
  }
  static std::string Sim(const std::string& name) { return base_ + "/sim/" + name; }
  static void Run(const std::string& args) {
    const CommandResult r = RunChambercal(args);
    ASSERT_EQ(r.exit_code, 0) << "chambercal " << args << "\n" << r.err;
  }
  std::string Ingest(const std::string& name, const std::string& reading) {
    const std::string out = tmp_.File(name);
    Run("ingest " + Sim("log.csv") + " --plan " + Sim("plan.csv") + " -o " + out + " " + reading);
    return out;
  }

  TempDir tmp_;
  static std::string base_;
  static std::string setup_error_;
};

std::string Determinism::base_;
std::string Determinism::setup_error_;

TEST_F(Determinism, SimulateIsByteIdentical) {
  for (const char* extra : {"", " --gzip"}) {
    SCOPED_TRACE(extra);
    Run(std::string(kSimulate) + extra + " -o " + (tmp_.File("a")));
    Run(std::string(kSimulate) + extra + " -o " + (tmp_.File("b")));
    const std::string log = *extra ? "log.csv.gz" : "log.csv";
    for (const std::string& f : {log, std::string("plan.csv"), std::string("truth.json")}) {
      const std::string a = Slurp(tmp_.File("a/" + f));
      ASSERT_FALSE(a.empty()) << f;
      EXPECT_TRUE(a == Slurp(tmp_.File("b/" + f))) << f << " differs between runs";
    }
    if (!*extra) {
      EXPECT_TRUE(Slurp(tmp_.File("a/log.csv")) == Slurp(Sim("log.csv")))
          << "log.csv differs from the fixture's run";
    }
    fs::remove_all(tmp_.File("a"));
    fs::remove_all(tmp_.File("b"));
  }
}

TEST_F(Determinism, IngestIsByteIdenticalAcrossThreadsAndBlockSizes) {
  // 4096 bytes is the smallest block the reader takes; 0.004 MiB = 4194 bytes.
  const std::map<std::string, std::string> variants = {
      {"default.json", ""},
      {"t1.json", "--threads 1"},
      {"t1_small.json", "--threads 1 --block-mib 0.004"},
      {"t2_small.json", "--threads 2 --block-mib 0.004"},
      {"t2_mid.json", "--threads 2 --block-mib 0.05"},
      {"t4_small.json", "--threads 4 --block-mib 0.004"},
      {"t2_again.json", "--threads 2 --block-mib 0.004"},
  };
  std::map<std::string, std::string> bytes;
  for (const auto& [name, reading] : variants) {
    bytes[name] = Slurp(Ingest(name, reading));
    if (HasFatalFailure()) return;
  }
  const std::string& ref = bytes.at("t1.json");
  ASSERT_GT(ref.size(), 1000u);
  for (const auto& [name, b] : bytes) {
    EXPECT_TRUE(b == ref) << name << " (" << variants.at(name) << ") differs from --threads 1";
  }
}

TEST_F(Determinism, FitAndThermalAreByteIdentical) {
  const std::string plateaus = Ingest("plateaus.json", "");
  if (HasFatalFailure()) return;
  for (const char* run : {"a", "b"}) {
    Run("fit " + plateaus + " -o " + (tmp_.File(std::string("fit_") + run + ".json")));
    Run("thermal " + (tmp_.File(std::string("fit_") + run + ".json")) + " -o " +
        (tmp_.File(std::string("model_") + run + ".json")));
    if (HasFatalFailure()) return;
  }
  EXPECT_TRUE(Slurp(tmp_.File("fit_a.json")) == Slurp(tmp_.File("fit_b.json"))) << "fit.json differs";
  EXPECT_TRUE(Slurp(tmp_.File("model_a.json")) == Slurp(tmp_.File("model_b.json"))) << "model.json differs";
  // The plateaus from a multi-threaded read give the same fit.
  const std::string threaded = Ingest("plateaus_t2.json", "--threads 2 --block-mib 0.004");
  Run("fit " + threaded + " -o " + (tmp_.File("fit_t2.json")));
  EXPECT_TRUE(Slurp(tmp_.File("fit_a.json")) == Slurp(tmp_.File("fit_t2.json")));
}

TEST_F(Determinism, ReportIsByteIdentical) {
  const std::string plateaus = Ingest("plateaus.json", "");
  Run("fit " + plateaus + " -o " + (tmp_.File("fit.json")));
  Run("thermal " + (tmp_.File("fit.json")) + " -o " + (tmp_.File("model.json")));
  if (HasFatalFailure()) return;
  for (const char* run : {"ra", "rb"}) {
    Run("report --plateaus " + plateaus + " --fit " + (tmp_.File("fit.json")) + " --model " +
        (tmp_.File("model.json")) + " -o " + tmp_.File(run));
    if (HasFatalFailure()) return;
  }
  int files = 0;
  for (const auto& e : fs::recursive_directory_iterator(tmp_.File("ra"))) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), tmp_.File("ra"));
    ++files;
    EXPECT_TRUE(Slurp(e.path().string()) == Slurp((tmp_.path() / "rb" / rel).string()))
        << "report/" << rel.string() << " differs between runs";
  }
  EXPECT_GT(files, 0);
}

}  // namespace
}  // namespace chambercal
