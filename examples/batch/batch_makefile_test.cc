// The batch Makefile (examples/batch/Makefile) run by GNU Make on three
// simulated units: `make -j2` builds every unit's plateaus.json, fit.json,
// model.json and report/ and the fleet summary; every artifact is read back;
// then touching one log must rebuild exactly that unit's four targets and the
// summary (checked twice: the targets Make says it remade, `--debug=b`, and
// the modification times of every file under OUT), and a further run must
// find everything up to date (`make -q`).
//
// A Makefile with a missing or extra edge fails here: a report that does not
// depend on its model is not remade, a summary that does not depend on the
// reports is remade too early or not at all, an ingest rule that depends on
// every log rebuilds the other units.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "tests/temp_dir.h"

namespace chambercal {
namespace {
namespace fs = std::filesystem;

std::string Slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

struct ShellResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr interleaved
};

// Runs a shell command with its output captured in `log`.
ShellResult Shell(const std::string& cmd, const fs::path& log) {
  const int status = std::system((cmd + " > " + Quote(log.string()) + " 2>&1 </dev/null").c_str());
  ShellResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.output = Slurp(log);
  return r;
}

using chambercal::testing::TempDir;

// A short sweep: three plateaus (a thermal model needs a span, and three give
// it a curve to plot), a fast chamber and 1.5 s holds, about 75k rows per log.
// Each unit is simulated from its own seed, so the three models differ.
std::string SimulateArgs(int seed, const std::string& unit, const fs::path& dir, bool gzip) {
  return "simulate --seed " + std::to_string(seed) + " --unit " + unit +
         " --plateaus=-10,20,50 --hold-s 1.5 --noise-interval-s 10 --dwell-after-s 2"
         " --ramp-c-per-min 30 --sensor-lag-s 10 --self-heating-tau-s 10 --min-soak-s 10"
         " --settle-c-per-min 0.2" +
         (gzip ? " --gzip" : "") + " -o " + Quote(dir.string());
}

// Every regular file under `dir` with its modification time.
std::map<std::string, fs::file_time_type> Mtimes(const fs::path& dir) {
  std::map<std::string, fs::file_time_type> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = e.last_write_time();
  }
  return out;
}

// The targets `make --debug=b` reports it had to remake (phony `all` aside).
std::set<std::string> RemadeTargets(const std::string& make_output, const fs::path& out_dir) {
  std::set<std::string> targets;
  static const std::regex kRemake("Must remake target '([^']+)'");
  for (std::sregex_iterator it(make_output.begin(), make_output.end(), kRemake), end; it != end;
       ++it) {
    const std::string t = (*it)[1];
    if (t == "all") continue;
    targets.insert(fs::relative(fs::path(t), out_dir).string());
  }
  return targets;
}

class BatchMakefile : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(CHAMBERCAL_GNU_MAKE)) GTEST_SKIP() << "GNU Make not found";
    logs_ = tmp_.path() / "logs";
    out_ = tmp_.path() / "out";
    fs::create_directories(logs_);
  }

  // `make -f examples/batch/Makefile LOGS=... OUT=... CHAMBERCAL=... <args>`,
  // isolated from a Make that may be running the test suite.
  ShellResult Make(const std::string& args, const std::string& log_name) {
    const std::string cmd = "env -u MAKEFLAGS -u MFLAGS -u MAKELEVEL -u MAKEOVERRIDES " +
                            Quote(CHAMBERCAL_GNU_MAKE) + " -f " + Quote(CHAMBERCAL_BATCH_MAKEFILE) +
                            " LOGS=" + Quote(logs_.string()) + " OUT=" + Quote(out_.string()) +
                            " CHAMBERCAL=" + Quote(CHAMBERCAL_BINARY) + " " + args;
    return Shell(cmd, tmp_.path() / log_name);
  }

  TempDir tmp_;
  fs::path logs_, out_;
};

TEST_F(BatchMakefile, BuildsThreeUnitsAndRebuildsOnlyTheTouchedOne) {
  // Three units; IMU-002's log is plain CSV, the others gzip, so both ingest
  // rules run.
  const std::vector<std::string> units = {"IMU-001", "IMU-002", "IMU-003"};
  for (size_t i = 0; i < units.size(); ++i) {
    const bool gzip = units[i] != "IMU-002";
    const fs::path sim = tmp_.path() / ("sim-" + units[i]);
    const ShellResult r = Shell(std::string(CHAMBERCAL_BINARY) + " " +
                                    SimulateArgs(static_cast<int>(i) + 11, units[i], sim, gzip),
                                tmp_.path() / "simulate.log");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string log = gzip ? "log.csv.gz" : "log.csv";
    fs::copy_file(sim / log, logs_ / (units[i] + (gzip ? ".csv.gz" : ".csv")));
    // The default 27-pose plan is the same for every seed; the batch has one.
    if (i == 0) fs::copy_file(sim / "plan.csv", logs_ / "plan.csv");
    EXPECT_EQ(Slurp(sim / "plan.csv"), Slurp(logs_ / "plan.csv"));
  }

  const ShellResult list = Make("list", "make_list.log");
  ASSERT_EQ(list.exit_code, 0) << list.output;
  EXPECT_EQ(list.output, "IMU-001 IMU-002 IMU-003\n") << "plan.csv must not be taken for a unit";

  // First build, two jobs.
  const ShellResult first = Make("-j2", "make_first.log");
  ASSERT_EQ(first.exit_code, 0) << first.output;

  // Every artifact exists and reads back as the unit's.
  for (const std::string& unit : units) {
    SCOPED_TRACE(unit);
    const fs::path d = out_ / unit;
    const PlateausArtifact plateaus = ReadPlateaus((d / "plateaus.json").string());
    EXPECT_EQ(plateaus.unit_id, unit);
    EXPECT_EQ(plateaus.plateaus.size(), 3u);
    const FitArtifact fit = ReadFit((d / "fit.json").string());
    EXPECT_EQ(fit.unit_id, unit);
    const ThermalModel model = ReadModel((d / "model.json").string());
    EXPECT_EQ(model.unit_id, unit);

    const std::string html = Slurp(d / "report/index.html");
    EXPECT_NE(html.find(unit), std::string::npos);
    EXPECT_NE(html.find("</html>"), std::string::npos) << "index.html is truncated";
    EXPECT_EQ(Slurp(d / "report/datasheet.pdf").substr(0, 5), "%PDF-");
    // Every image the page shows is beside it and is a PNG.
    static const std::regex kImg("<img[^>]* src=\"([^\"]+)\"");
    int images = 0;
    for (std::sregex_iterator it(html.begin(), html.end(), kImg), end; it != end; ++it, ++images) {
      const std::string src = (*it)[1];
      EXPECT_EQ(Slurp(d / "report" / src).substr(0, 8), "\x89PNG\r\n\x1a\n") << src;
    }
    EXPECT_GE(images, 5);
  }

  // The fleet summary lists the three units and links to their reports.
  const std::string fleet_html = Slurp(out_ / "fleet/index.html");
  std::istringstream csv(Slurp(out_ / "fleet/fleet.csv"));
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line.rfind("unit_id,verdict,", 0), 0u) << line;
  std::vector<std::string> fleet_units;
  while (std::getline(csv, line)) {
    // First field, CSV-quoted when it is text: "IMU-001",PASS,...
    std::string id = line.substr(0, line.find(','));
    if (id.size() >= 2 && id.front() == '"' && id.back() == '"') id = id.substr(1, id.size() - 2);
    fleet_units.push_back(id);
  }
  EXPECT_EQ(fleet_units, units);
  for (const std::string& unit : units) {
    EXPECT_NE(fleet_html.find("href=\"../" + unit + "/report/index.html\""), std::string::npos)
        << unit;
  }

  // Three units are too few for robust z-scores: no outlier flags, and the
  // page says why (report/fleet.h, FleetOptions::outlier_min_units).
  EXPECT_NE(fleet_html.find("no outlier flags: the robust z needs ≥ 8 units, these 3 are judged "
                            "against the limits only"),
            std::string::npos);
  EXPECT_EQ(fleet_html.find(" (z = "), std::string::npos) << "a unit is flagged as an outlier";

  // No page names a folder of the machine that made it: the sensor profile
  // (found in the source tree's datasets/profiles) is named by name and
  // content hash. The pages do show the paths the Makefile passed (under the
  // temporary folder), so the check holds when that folder lies elsewhere.
  const std::string source_dir = fs::path(CHAMBERCAL_SOURCE_DIR).lexically_normal().string();
  const std::string build_dir =
      fs::path(CHAMBERCAL_BINARY).parent_path().parent_path().lexically_normal().string();
  const std::string tmp_dir = tmp_.path().string();
  if (tmp_dir.rfind(source_dir, 0) != 0 && tmp_dir.rfind(build_dir, 0) != 0) {
    for (const std::string& page :
         {std::string("fleet"), units[0] + "/report", units[1] + "/report", units[2] + "/report"}) {
      const std::string html = Slurp(out_ / page / "index.html");
      EXPECT_EQ(html.find(source_dir), std::string::npos) << page;
      EXPECT_EQ(html.find(build_dir), std::string::npos) << page;
    }
    const std::string profile =
        ReadPlateaus((out_ / units[0] / "plateaus.json").string()).sensor_profile;
    EXPECT_NE(Slurp(out_ / units[0] / "report/index.html").find(profile + " (sha256 "),
              std::string::npos)
        << profile;
  }

  // The summary links to the reports: it is written after every one of them.
  const auto fleet_time = [&] { return fs::last_write_time(out_ / "fleet/index.html"); };
  for (const std::string& unit : units) {
    EXPECT_GE(fleet_time(), fs::last_write_time(out_ / unit / "report/index.html")) << unit;
  }

  // Nothing to do right after the build.
  const ShellResult noop = Make("-q", "make_q1.log");
  EXPECT_EQ(noop.exit_code, 0) << "targets out of date right after a build:\n"
                               << Make("-n", "make_n1.log").output;

  // Touch one log: only that unit and the summary are rebuilt.
  const auto before = Mtimes(out_);
  const fs::path touched = logs_ / "IMU-002.csv";
  const auto now = fs::file_time_type::clock::now();
  for (const auto& [path, t] : before) ASSERT_LT(t, now) << path;
  fs::last_write_time(touched, now);
  const ShellResult second = Make("-j2 --debug=b", "make_second.log");
  ASSERT_EQ(second.exit_code, 0) << second.output;

  const std::set<std::string> expected_remade = {"IMU-002/plateaus.json", "IMU-002/fit.json",
                                                 "IMU-002/model.json", "IMU-002/report/index.html",
                                                 "fleet/index.html"};
  EXPECT_EQ(RemadeTargets(second.output, out_), expected_remade) << second.output;

  const auto after = Mtimes(out_);
  for (const auto& [path, t] : before) {
    SCOPED_TRACE(path);
    const auto it = after.find(path);
    ASSERT_NE(it, after.end()) << "deleted by the rebuild";
    const bool rebuilt = path.rfind("IMU-002/", 0) == 0 || path.rfind("fleet/", 0) == 0;
    if (rebuilt) {
      EXPECT_GT(it->second, t) << "not rebuilt";
      EXPECT_GE(it->second, fs::last_write_time(touched)) << "older than the touched log";
    } else {
      EXPECT_EQ(it->second, t) << "rebuilt although its unit did not change";
    }
  }
  EXPECT_EQ(after.size(), before.size());
  EXPECT_GE(fleet_time(), fs::last_write_time(out_ / "IMU-002/report/index.html"));

  // And up to date again.
  const ShellResult again = Make("-q", "make_q2.log");
  EXPECT_EQ(again.exit_code, 0) << "targets out of date after the rebuild:\n"
                                << Make("-n", "make_n2.log").output;
}

// A stage that fails after writing part of its output must not leave a
// target Make would take as up to date (.DELETE_ON_ERROR), and `make -k`
// still builds the other units as far as they go. A stand-in for chambercal
// writes half a file to its -o target and fails for one unit.
TEST_F(BatchMakefile, AFailedStageLeavesNoTarget) {
  const fs::path fake = tmp_.path() / "fake-chambercal";
  {
    std::ofstream f(fake);
    f << "#!/bin/sh\n"
         "# Writes its -o target; fails half-way for unit 'bad'.\n"
         "stage=$1; out=\n"
         "while [ $# -gt 0 ]; do [ \"$1\" = -o ] && out=$2; shift; done\n"
         "case $out in */bad/*) printf 'partial' > \"$out\"; exit 3;; esac\n"
         "if [ \"$stage\" = report ] || [ \"$stage\" = fleet ]; then\n"
         "  mkdir -p \"$out\" && echo '<html></html>' > \"$out/index.html\"\n"
         "else echo '{}' > \"$out\"; fi\n";
  }
  fs::permissions(fake, fs::perms::owner_all);
  for (const char* name : {"good.csv", "bad.csv.gz", "plan.csv"}) {
    std::ofstream(logs_ / name) << "x\n";
  }
  const std::string cmd = "env -u MAKEFLAGS -u MFLAGS -u MAKELEVEL -u MAKEOVERRIDES " +
                          Quote(CHAMBERCAL_GNU_MAKE) + " -k -j2 -f " +
                          Quote(CHAMBERCAL_BATCH_MAKEFILE) + " LOGS=" + Quote(logs_.string()) +
                          " OUT=" + Quote(out_.string()) + " CHAMBERCAL=" + Quote(fake.string());
  const ShellResult r = Shell(cmd, tmp_.path() / "make.log");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(out_ / "bad/plateaus.json")) << r.output;
  EXPECT_TRUE(fs::exists(out_ / "good/report/index.html")) << r.output;
  EXPECT_FALSE(fs::exists(out_ / "fleet/index.html")) << "summary built without every unit";
}

TEST_F(BatchMakefile, RefusesAUnitWithBothLogLayouts) {
  for (const char* name : {"u1.csv", "u1.csv.gz", "plan.csv"}) std::ofstream(logs_ / name) << "x\n";
  const ShellResult r = Make("-n", "make.log");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("both <unit>.csv and <unit>.csv.gz"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("u1"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace chambercal
