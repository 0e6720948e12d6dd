// Atomic outputs under SIGKILL: a stage killed while it writes leaves the
// previous version of its target or none, never a partial file.
//
// core/atomic_file.h writes every output to ".<name>.tmp.<pid>.<n>" in the
// target's folder, fsyncs it and renames it over the target. A kill before
// the rename leaves the target untouched plus that temporary; Make never
// looks at the temporary (it is not a target and its name is unique per
// process), so the next `make` re-runs the stage, which writes a fresh
// temporary and renames it into place. .gitignore ignores "*.tmp.*".
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <regex>
#include <thread>

#include "core/artifacts.h"
#include "core/error.h"
#include "core/pose_plan.h"
#include "tests/hardening_util.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::AtomicTemporaries;
using testing::RunChambercal;
using testing::Slurp;
using testing::SpawnChambercal;
using testing::TempDir;

namespace fs = std::filesystem;

// A sweep of about 1 GB of CSV (1 kHz, long noise intervals): it cannot be
// written before the kill, whatever the machine.
const std::vector<std::string> kBigSimulate = {"simulate",           "--seed", "2",
                                               "--rate-hz",          "1000",   "--plateaus=-40,85",
                                               "--noise-interval-s", "2500"};

long long TempBytes(const fs::path& dir, const std::string& target) {
  long long n = 0;
  std::error_code ec;
  for (const auto& t : AtomicTemporaries(dir, target)) {
    const auto s = fs::file_size(dir / t, ec);
    if (!ec) n = std::max<long long>(n, static_cast<long long>(s));
  }
  return n;
}

// Starts `args` (plus -o out), waits until the temporary of `target` in
// `watch_dir` holds at least `min_bytes` (so the kill lands in the middle of
// writing it), waits `extra` more, then SIGKILLs the process. Returns false
// (after reporting) if the process ended by itself.
bool KillWhileWriting(std::vector<std::string> args, const fs::path& watch_dir,
                      const std::string& target, long long min_bytes,
                      std::chrono::milliseconds extra) {
  const pid_t pid = SpawnChambercal(args);
  EXPECT_GT(pid, 0);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  int status = 0;
  while (TempBytes(watch_dir, target) < min_bytes) {
    if (::waitpid(pid, &status, WNOHANG) == pid) {
      ADD_FAILURE() << "the stage ended (status " << status << ") before writing " << min_bytes
                    << " bytes of " << target;
      return false;
    }
    if (std::chrono::steady_clock::now() > deadline) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::this_thread::sleep_for(extra);
  ::kill(pid, SIGKILL);
  EXPECT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
      << "the stage was not killed mid-write (status " << status << ")";
  return WIFSIGNALED(status);
}

// Every file of `dir` is one of `targets` or a temporary of one.
void ExpectOnlyTargetsAndTemporaries(const fs::path& dir, const std::vector<std::string>& targets) {
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    bool ok = std::find(targets.begin(), targets.end(), n) != targets.end();
    for (const auto& t : targets) {
      ok |= std::regex_match(n, std::regex("\\." + std::regex_replace(t, std::regex("\\."), "\\.") +
                                           "\\.tmp\\.[0-9]+\\.[0-9]+"));
    }
    EXPECT_TRUE(ok) << "unexpected file after the kill: " << n;
  }
}

TEST(AtomicKill, SimulateKilledWithoutPreviousOutputLeavesNoLog) {
  TempDir tmp;
  const fs::path out = tmp.path() / "sim";
  std::vector<std::string> args = kBigSimulate;
  args.insert(args.end(), {"-o", out.string()});
  ASSERT_TRUE(KillWhileWriting(args, out, "log.csv", 1 << 20, std::chrono::milliseconds(100)));
  EXPECT_FALSE(fs::exists(out / "log.csv")) << "a partial log.csv was left";
  EXPECT_LE(AtomicTemporaries(out, "log.csv").size(), 1u);
  // plan.csv and truth.json may or may not exist yet; if they do they are
  // complete.
  if (fs::exists(out / "plan.csv")) {
    EXPECT_NO_THROW(ReadPosePlan((out / "plan.csv").string()));
  }
  if (fs::exists(out / "truth.json")) {
    EXPECT_NO_THROW(ReadTruth((out / "truth.json").string()));
  }
  ExpectOnlyTargetsAndTemporaries(out, {"log.csv", "plan.csv", "truth.json"});
}

// Killed at several points of writing a big log over a previous complete
// sweep: the previous log survives byte for byte; then an uninterrupted run
// replaces it despite the leftover temporaries (as a re-run `make` would).
TEST(AtomicKill, SimulateKilledMidWriteKeepsThePreviousLog) {
  TempDir tmp;
  const fs::path out = tmp.path() / "sim";
  const std::string small =
      "simulate --seed 1 --plateaus=25 --hold-s 1 --noise-interval-s 1 -o " + out.string();
  auto r = RunChambercal(small);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string log_before = Slurp((out / "log.csv").string());
  const std::string plan_before = Slurp((out / "plan.csv").string());
  const std::string truth_before = Slurp((out / "truth.json").string());
  ASSERT_GT(log_before.size(), 1000u);

  std::vector<std::string> args = kBigSimulate;
  args.insert(args.end(), {"-o", out.string()});
  const long long sizes[] = {64 << 10, 4 << 20, 16 << 20};
  const int extra_ms[] = {0, 37, 250};
  for (int k = 0; k < 3; ++k) {
    SCOPED_TRACE("kill " + std::to_string(k));
    ASSERT_TRUE(
        KillWhileWriting(args, out, "log.csv", sizes[k], std::chrono::milliseconds(extra_ms[k])));
    EXPECT_EQ(Slurp((out / "log.csv").string()), log_before)
        << "log.csv is not the previous complete version";
    // plan.csv is the same default plan in both runs; truth.json is the
    // previous one or a complete new one.
    EXPECT_EQ(Slurp((out / "plan.csv").string()), plan_before);
    const std::string truth = Slurp((out / "truth.json").string());
    if (truth != truth_before) {
      EXPECT_NO_THROW(ReadTruth((out / "truth.json").string()));
    }
    ExpectOnlyTargetsAndTemporaries(out, {"log.csv", "plan.csv", "truth.json"});
  }
  EXPECT_GE(AtomicTemporaries(out, "log.csv").size(), 1u);

  r = RunChambercal(small);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Slurp((out / "log.csv").string()), log_before);
  EXPECT_EQ(Slurp((out / "truth.json").string()), truth_before);
}

// ingest writes plateaus.json only at the end: killed while reading a log,
// the previous plateaus.json stays. A kill that lands after the rename (the
// stage was closing its files or exiting) finds the complete new version.
TEST(AtomicKill, IngestKilledKeepsThePreviousArtifact) {
  TempDir tmp;
  const std::string d = tmp.path().string();
  auto r = RunChambercal("simulate --seed 3 --plateaus=25 --hold-s 1 --noise-interval-s 1 -o " + d +
                         "/small");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunChambercal("ingest " + d + "/small/log.csv --plan " + d + "/small/plan.csv -o " + d +
                    "/plateaus.json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::string before = Slurp(d + "/plateaus.json");
  // A ~50 MB log to read.
  r = RunChambercal("simulate --seed 4 --rate-hz 1000 --plateaus=25 --noise-interval-s 300 -o " +
                    d + "/big");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_GT(fs::file_size(d + "/big/log.csv"), 20u << 20);
  // The complete result, and how long it takes here: the kills come at a
  // fraction of that, while the log is being read (ingest reads 50 MB in
  // well under 0.1 s on a fast machine).
  const std::string ingest_big = "ingest " + d + "/big/log.csv --plan " + d + "/big/plan.csv -o ";
  const auto t0 = std::chrono::steady_clock::now();
  r = RunChambercal(ingest_big + d + "/complete.json");
  const auto full = std::chrono::steady_clock::now() - t0;
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string complete = Slurp(d + "/complete.json");
  fs::remove(d + "/complete.json");
  int kept = 0;
  for (int eighths : {1, 2, 4}) {
    SCOPED_TRACE("kill after " + std::to_string(eighths) + "/8 of a run");
    const pid_t pid = SpawnChambercal(
        {"ingest", d + "/big/log.csv", "--plan", d + "/big/plan.csv", "-o", d + "/plateaus.json"});
    std::this_thread::sleep_for(full * eighths / 8);
    ::kill(pid, SIGKILL);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    const std::string now = Slurp(d + "/plateaus.json");
    if (!WIFSIGNALED(status) || now != before) {
      // Finished, or killed after the rename: the complete new version,
      // which becomes the previous one.
      EXPECT_EQ(now, complete) << "plateaus.json is neither the previous nor the complete version";
      before = now;
      continue;
    }
    ++kept;
  }
  // An eighth of a run has not got to the rename, whatever the machine.
  EXPECT_GE(kept, 1) << "no kill landed while the log was read";
  ExpectOnlyTargetsAndTemporaries(tmp.path(), {"plateaus.json", "small", "big"});
}

}  // namespace
}  // namespace chambercal
