// Helpers for tests that run the `chambercal` binary.
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "tests/temp_dir.h"

namespace chambercal::testing {

struct CommandResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

inline std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs `chambercal <args>` through the shell; captures stdout and stderr.
inline CommandResult RunChambercal(const std::string& args) {
  static int counter = 0;
  const auto dir = std::filesystem::temp_directory_path();
  const std::string base = (dir / ("chambercal-cmd-" + std::to_string(::getpid()) + "-" +
                                   std::to_string(counter++)))
                               .string();
  const std::string cmd = std::string(CHAMBERCAL_BINARY) + " " + args + " >" + base + ".out 2>" +
                          base + ".err </dev/null";
  const int status = std::system(cmd.c_str());
  CommandResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = Slurp(base + ".out");
  r.err = Slurp(base + ".err");
  std::remove((base + ".out").c_str());
  std::remove((base + ".err").c_str());
  return r;
}

// The one-plateau sweep of the CLI tests of fit's checks: simulate (25 degC,
// default 27-pose plan, `simulate_flags`) -> ingest -> fit (`fit_flags`) in
// `dir` (dir/sim/, dir/plateaus.json, dir/fit.json). Returns the first
// stage that failed (exit code != 0), else the fit's result.
inline CommandResult OnePlateauSweep(const std::string& dir, int seed,
                                     const std::string& simulate_flags,
                                     const std::string& fit_flags,
                                     const std::string& ingest_flags = "") {
  const std::string steps[] = {
      "simulate --seed " + std::to_string(seed) +
          " --plateaus=25 --settle-c-per-min 0.005 --noise-interval-s 20 " + simulate_flags +
          " -o " + dir + "/sim",
      "ingest " + dir + "/sim/log.csv --plan " + dir + "/sim/plan.csv " + ingest_flags +
          " -o " + dir + "/plateaus.json",
      "fit " + dir + "/plateaus.json " + fit_flags + " -o " + dir + "/fit.json"};
  CommandResult r;
  for (const std::string& step : steps) {
    r = RunChambercal(step);
    if (r.exit_code != 0) return r;
  }
  return r;
}

inline bool SharedDataPresent() {
  return std::filesystem::exists(std::string(CHAMBERCAL_SHARED_DIR) + "/datasets");
}

}  // namespace chambercal::testing
