// Bad input through the command line: every case names the exact message
// class ("<kind> error"), a distinctive fragment of the message, the exit
// code and, where the problem has one, the file:line:column; and checks that
// the failed stage left neither its output nor a temporary of it. CRLF line
// ends and a UTF-8 byte order mark are not bad input: they must give the same
// plateaus as the clean file.
//
// The inputs are edits of one small clean sweep (two plateaus, 2 s holds)
// simulated once per test binary, with its plateaus.json, fit.json and
// model.json from the clean pipeline.
#include <gtest/gtest.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "core/artifacts.h"
#include "core/error.h"
#include "core/text_util.h"
#include "tests/hardening_util.h"
#include "tests/test_util.h"

namespace chambercal {
namespace {

using testing::CommandResult;
using testing::CsvLog;
using testing::ExpectError;
using testing::ExpectNoOutput;
using testing::RunChambercal;
using testing::Slurp;
using testing::TempDir;
using testing::WriteText;
using Json = nlohmann::ordered_json;

constexpr int kUsageExit = 2, kInputExit = 3, kIoExit = 4, kNumericalExit = 5;

// 1-based byte column of field `col` (0-based) in a CSV line.
int ColumnOf(const std::string& line, int col) {
  size_t pos = 0;
  for (int c = 0; c < col; ++c) pos = line.find(',', pos) + 1;
  return static_cast<int>(pos) + 1;
}

std::string Gzip(const std::string& bytes) {
  z_stream z{};
  deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&z, bytes.size()) + 64, '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data()));
  z.avail_in = static_cast<uInt>(bytes.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

class BadInput : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    base_ = testing::SharedFixture(
        "bad-input",
        {"simulate --plateaus=-10,40 --hold-s 2 --noise-interval-s 5 -o {dir}/sim",
         "ingest {dir}/sim/log.csv --plan {dir}/sim/plan.csv -o {dir}/plateaus.json",
         "fit {dir}/plateaus.json -o {dir}/fit.json", "thermal {dir}/fit.json -o {dir}/model.json"},
        &setup_error_);
    if (!setup_error_.empty()) return;
    clean_text_ = Slurp(Base("sim/log.csv"));
    clean_ = CsvLog::Parse(clean_text_);
    plan_text_ = Slurp(Base("sim/plan.csv"));
  }

  void SetUp() override {
    if (!setup_error_.empty()) GTEST_FAIL() << setup_error_;
  }

  static std::string Base(const std::string& name) { return base_ + "/" + name; }
  std::string Path(const std::string& name) const { return dir_.File(name); }

  // Writes `log` (and `plan`, default: the clean plan) into this test's
  // folder and runs ingest on them into plateaus.json.
  CommandResult Ingest(const std::string& log, const std::string& plan = plan_text_,
                       const std::string& extra = "") {
    WriteText(Path("log.csv"), log);
    WriteText(Path("plan.csv"), plan);
    return RunChambercal("ingest " + Path("log.csv") + " --plan " + Path("plan.csv") + " -o " +
                         Path("plateaus.json") + extra);
  }
  // Runs ingest and expects an input error located in the log.
  void ExpectLogError(const std::string& log, const std::string& fragment,
                      const std::string& where_suffix) {
    const CommandResult r = Ingest(log);
    ExpectError(r, kInputExit, "input", fragment, Path("log.csv") + where_suffix);
    ExpectNoOutput(Path("plateaus.json"));
  }
  static std::string Loc(long long line, int col) {
    return ":" + std::to_string(line) + ":" + std::to_string(col) + ": ";
  }
  // Index of the first settled row (pose >= 0) after `from`.
  static size_t FirstPoseRow(size_t from = 0) {
    for (size_t i = from; i < clean_.rows.size(); ++i) {
      if (clean_.Field(i, "pose") != "-1") return i;
    }
    return std::string::npos;
  }
  // The plateaus artifact without the file list (which names the log's path).
  static Json Comparable(const std::string& plateaus_path) {
    Json j = Json::parse(Slurp(plateaus_path));
    j["summary"].erase("files");
    return j;
  }
  // The clean log with the pose column set to -1 for every id not in `keep`.
  static std::string KeepPoses(const std::set<int>& keep) {
    CsvLog log = clean_;
    const int col = log.Column("pose");
    for (auto& row : log.rows) {
      auto f = testing::SplitCsv(row);
      if (!keep.count(std::stoi(f[col]))) f[col] = "-1";
      row = testing::JoinCsv(f);
    }
    return log.Format();
  }
  // Writes `j` as this test's artifact `name` and returns its path.
  std::string WriteJson(const std::string& name, const Json& j) {
    WriteText(Path(name), j.dump(1));
    return Path(name);
  }

  TempDir dir_;
  static std::string base_;  // the shared clean fixture (read only)
  static std::string setup_error_;
  static std::string clean_text_, plan_text_;
  static CsvLog clean_;
};

std::string BadInput::base_;
std::string BadInput::setup_error_;
std::string BadInput::clean_text_, BadInput::plan_text_;
CsvLog BadInput::clean_;

// ------------------------------------------------------------ log structure

TEST_F(BadInput, EmptyLog) { ExpectLogError("", "log file is empty", ": "); }

TEST_F(BadInput, HeaderOnly) {
  CsvLog log = clean_;
  log.rows.clear();
  ExpectLogError(log.Format(), "log has a header but no data rows", ":");
}

TEST_F(BadInput, MetadataOnly) {
  std::string text;
  for (const auto& l : clean_.preamble) text += l + "\n";
  ExpectLogError(text, "log has no header row", ":");
}

// The logger died in the middle of a row: the file ends after three fields
// without a line break. That is not data: the line is dropped with a
// warning (in both --bad-rows modes) and the plateaus are those of the log
// without it, plus its count, listing and note.
TEST_F(BadInput, TruncatedLastRowIsDroppedWithAWarning) {
  CsvLog log = clean_;
  log.rows.pop_back();
  const CommandResult whole = Ingest(log.Format());
  ASSERT_EQ(whole.exit_code, 0) << whole.err;
  Json want = Comparable(Path("plateaus.json"));
  const auto f = testing::SplitCsv(clean_.rows.back());
  log.rows.push_back(f[0] + "," + f[1] + "," + f[2]);
  std::string text = log.Format();
  text.pop_back();
  const long long line = log.LineOf(log.rows.size() - 1);
  for (const char* mode : {"", " --bad-rows skip"}) {
    const CommandResult r = Ingest(text, plan_text_, mode);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(
        r.err.find("ingest: warning: last line " + std::to_string(line) + " of " + Path("log.csv") +
                   " is cut short at the end of the file (row has 3 "
                   "fields, the header has 10, no line break): dropped"),
        std::string::npos)
        << r.err;
    Json got = Comparable(Path("plateaus.json"));
    EXPECT_EQ(got["summary"]["bad_rows"], Json::parse(R"({"cut_short_last_line": 1})"));
    EXPECT_EQ(got["summary"]["bad_rows_listed"][0]["line"], line);
    got["summary"].erase("bad_rows");
    got["summary"].erase("bad_rows_listed");
    got["summary"]["notes"].erase(got["summary"]["notes"].size() - 1);
    if (got["summary"]["notes"].empty()) got["summary"].erase("notes");
    EXPECT_EQ(got, want) << mode;
  }
}

// A garbled row in the middle: an error by default (MissingColumnInRow);
// with --bad-rows skip it is left out and listed, and the summary line says
// so; more bad rows than --max-bad-rows is an input error naming the first.
TEST_F(BadInput, GarbledRowIsSkippedOnRequest) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 3;
  const std::string garbled = log.rows[i].substr(0, log.rows[i].size() / 2) + "#@!";
  log.rows.insert(log.rows.begin() + static_cast<long>(i), garbled);
  const long long line = log.LineOf(i);
  const CommandResult r = Ingest(log.Format(), plan_text_, " --bad-rows skip");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("bad lines: 1 not read ("), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(Path("log.csv") + ":" + std::to_string(line) + ":"), std::string::npos)
      << r.err;
  Json got = Comparable(Path("plateaus.json"));
  ASSERT_EQ(got["summary"]["bad_rows_listed"].size(), 1u);
  EXPECT_EQ(got["summary"]["bad_rows_listed"][0]["line"], line);
  got["summary"].erase("bad_rows");
  got["summary"].erase("bad_rows_listed");
  for (auto& p : got["plateaus"]) {
    for (auto& pose : p["poses"]) pose.erase("bad_rows");
  }
  EXPECT_EQ(got, Comparable(Base("plateaus.json")));

  std::filesystem::remove(Path("plateaus.json"));
  const CommandResult over = Ingest(log.Format(), plan_text_, " --bad-rows skip --max-bad-rows 0");
  ExpectError(over, kInputExit, "input", "1 bad line by line " + std::to_string(line),
              Path("log.csv") + ":" + std::to_string(line) + ":");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, ExtraColumn) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 2;
  log.rows[i] += ",7";
  ExpectLogError(log.Format(), "row has 11 fields, the header has 10",
                 Loc(log.LineOf(i), static_cast<int>(log.rows[i].size()) - 1));
}

TEST_F(BadInput, MissingColumnInRow) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 3;
  auto f = testing::SplitCsv(log.rows[i]);
  f.pop_back();
  log.rows[i] = testing::JoinCsv(f);
  ExpectLogError(log.Format(), "row has 9 fields, the header has 10",
                 Loc(log.LineOf(i), static_cast<int>(log.rows[i].size()) + 1));
}

TEST_F(BadInput, MissingHeaderColumn) {
  CsvLog log = clean_;
  log.header = "t,temp_c,ax,ay,gx,gy,gz,pose,chamber_c";
  for (auto& row : log.rows) {
    auto f = testing::SplitCsv(row);
    f.erase(f.begin() + 4);
    row = testing::JoinCsv(f);
  }
  ExpectLogError(log.Format(), "missing required column 'az'",
                 ":" + std::to_string(log.preamble.size() + 1) + ":1: ");
}

TEST_F(BadInput, DuplicateHeaderColumn) {
  CsvLog log = clean_;
  log.header = "t,temp_c,ax,ay,az,gx,gy,gz,pose,ax";
  ExpectLogError(log.Format(), "header names column 'ax' twice",
                 Loc(static_cast<long long>(log.preamble.size()) + 1, ColumnOf(log.header, 9)));
}

// ------------------------------------------------------------ field values

TEST_F(BadInput, NonNumericField) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 2;
  log.SetField(i, "ax", "12a");
  ExpectLogError(log.Format(), "column 3 ('ax'): '12a' is not a finite number",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 2)));
}

TEST_F(BadInput, EmptyField) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 2 + 17;
  log.SetField(i, "az", "");
  ExpectLogError(log.Format(), "column 5 ('az') is empty",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 4)));
}

TEST_F(BadInput, NaNField) {
  CsvLog log = clean_;
  const size_t i = FirstPoseRow(log.rows.size() / 2);
  log.SetField(i, "gy", "nan");
  ExpectLogError(log.Format(), "column 7 ('gy'): 'nan' is not a finite number",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 6)));
}

TEST_F(BadInput, InfField) {
  CsvLog log = clean_;
  const size_t i = 1000;
  log.SetField(i, "temp_c", "-inf");
  ExpectLogError(log.Format(), "column 2 ('temp_c'): '-inf' is not a finite number",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 1)));
}

TEST_F(BadInput, OverflowingNumber) {
  // 1e999 is not a double: it must not become Inf.
  CsvLog log = clean_;
  const size_t i = 2000;
  log.SetField(i, "gz", "1e999");
  ExpectLogError(log.Format(), "column 8 ('gz'): '1e999' is not a finite number",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 7)));
}

TEST_F(BadInput, NonIntegerPose) {
  CsvLog log = clean_;
  const size_t i = FirstPoseRow(100);
  log.SetField(i, "pose", "2.5");
  ExpectLogError(log.Format(), "pose id must be an integer >= -1",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 8)));
}

TEST_F(BadInput, PoseNotInPlan) {
  CsvLog log = clean_;
  const size_t i = FirstPoseRow(log.rows.size() / 2);
  log.SetField(i, "pose", "99");
  ExpectLogError(log.Format(), "pose id 99 is not in the pose plan",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 8)));
}

// Every accelerometer sample of the log beyond the ADXL345's 13-bit register
// (+-4096 counts): no row can be used, and the message must say why.
TEST_F(BadInput, AllValuesBeyondFullScale) {
  CsvLog log = clean_;
  for (size_t i = 0; i < log.rows.size(); ++i) log.SetField(i, "ax", "99999");
  const CommandResult r = Ingest(log.Format());
  ExpectError(r, kInputExit, "input", "saturated", Path("log.csv"));
  ExpectNoOutput(Path("plateaus.json"));
}

// A few samples beyond full scale: those rows are rejected and counted, the
// rest of the pose is used (nothing silently dropped, nothing made up).
TEST_F(BadInput, SomeValuesBeyondFullScaleAreRejectedAndCounted) {
  CsvLog log = clean_;
  const size_t first = FirstPoseRow(log.rows.size() / 2) + 50;
  const std::string pose = log.Field(first, "pose");
  for (size_t i = first; i < first + 10; ++i) {
    ASSERT_EQ(log.Field(i, "pose"), pose);
    log.SetField(i, "ay", "-99999");
  }
  const CommandResult r = Ingest(log.Format());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const PlateausArtifact got = ReadPlateaus(Path("plateaus.json"));
  const PlateausArtifact clean = ReadPlateaus(Base("plateaus.json"));
  ASSERT_EQ(got.summary.rejected.count("saturated"), 1u);
  EXPECT_EQ(
      got.summary.rejected.at("saturated") -
          (clean.summary.rejected.count("saturated") ? clean.summary.rejected.at("saturated") : 0),
      10);
  EXPECT_EQ(got.summary.rows_used, clean.summary.rows_used - 10);
}

// ------------------------------------------------------------ time column

TEST_F(BadInput, NonMonotonicTime) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 2;
  const std::string a = log.Field(i, "t"), b = log.Field(i + 1, "t");
  log.SetField(i, "t", b);
  log.SetField(i + 1, "t", a);
  ExpectLogError(log.Format(), "time does not increase: t = " + a + " s after t = " + b + " s",
                 Loc(log.LineOf(i + 1), 1));
}

TEST_F(BadInput, DuplicatedTimestamp) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 4;
  const std::string t = log.Field(i - 1, "t");
  log.SetField(i, "t", t);
  ExpectLogError(log.Format(), "time does not increase: t = " + t + " s after t = " + t + " s",
                 Loc(log.LineOf(i), 1));
}

TEST_F(BadInput, DuplicatedRow) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 5;
  log.rows.insert(log.rows.begin() + static_cast<long>(i) + 1, log.rows[i]);
  ExpectLogError(log.Format(), "time does not increase", Loc(log.LineOf(i + 1), 1));
}

// A pause of the logger between the plateaus (while the chamber ramps): the
// same poses and statistics, only the times after the gap move.
TEST_F(BadInput, HugeTimeGapBetweenPlateausKeepsThePoses) {
  CsvLog log = clean_;
  const PlateausArtifact clean = ReadPlateaus(Base("plateaus.json"));
  ASSERT_EQ(clean.plateaus.size(), 2u);
  const double gap_s = 1e7;
  const double t_cut = 0.5 * (clean.plateaus[0].t_end_s + clean.plateaus[1].t_start_s);
  for (size_t i = 0; i < log.rows.size(); ++i) {
    const double t = std::stod(log.Field(i, "t"));
    if (t > t_cut) log.SetField(i, "t", FormatDouble(t + gap_s));
  }
  const CommandResult r = Ingest(log.Format());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const PlateausArtifact got = ReadPlateaus(Path("plateaus.json"));
  ASSERT_EQ(got.plateaus.size(), clean.plateaus.size());
  for (size_t p = 0; p < got.plateaus.size(); ++p) {
    ASSERT_EQ(got.plateaus[p].poses.size(), clean.plateaus[p].poses.size()) << "plateau " << p;
    for (size_t k = 0; k < got.plateaus[p].poses.size(); ++k) {
      const PoseStats& a = got.plateaus[p].poses[k];
      const PoseStats& b = clean.plateaus[p].poses[k];
      EXPECT_EQ(a.pose, b.pose);
      EXPECT_EQ(a.n_samples, b.n_samples);
      EXPECT_EQ(a.mean[0], b.mean[0]);
      EXPECT_EQ(a.mean[1], b.mean[1]);
    }
  }
  EXPECT_GT(got.summary.duration_s, clean.summary.duration_s + 0.99 * gap_s);
}

// A corrupted time stamp far in the future on the last row: must neither
// crash (bin index overflow) nor allocate for 1e300 s of trace.
TEST_F(BadInput, AbsurdTimeOnLastRow) {
  CsvLog log = clean_;
  log.SetField(log.rows.size() - 1, "t", "1e300");
  const CommandResult r = Ingest(log.Format());
  EXPECT_TRUE(r.exit_code == 0 || r.exit_code == kInputExit) << r.err;
  if (r.exit_code == 0) {
    const PlateausArtifact got = ReadPlateaus(Path("plateaus.json"));
    EXPECT_EQ(got.plateaus.size(), 2u);
  } else {
    ExpectError(r, kInputExit, "input", "", Path("log.csv"));
    ExpectNoOutput(Path("plateaus.json"));
  }
}

// A temperature column in the wrong unit or corrupted everywhere (1e300 degC):
// every settled row is a temperature glitch, nothing is left to average, and
// the message says why the rows went.
TEST_F(BadInput, AbsurdTemperatureInEveryRow) {
  CsvLog log = clean_;
  for (size_t i = 0; i < log.rows.size(); ++i) log.SetField(i, "temp_c", "1e300");
  const CommandResult r = Ingest(log.Format());
  ExpectError(r, kInputExit, "input", "no settled pose run in the log", Path("log.csv") + ": ");
  ExpectError(r, kInputExit, "input", "temp_glitch", Path("log.csv") + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

// ------------------------------------------------------------ encodings: must work

TEST_F(BadInput, CrlfLineEndsGiveTheSamePlateaus) {
  const CommandResult r = Ingest(clean_.Format("\r\n"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Comparable(Path("plateaus.json")), Comparable(Base("plateaus.json")));
}

TEST_F(BadInput, Utf8BomGivesTheSamePlateaus) {
  const CommandResult r = Ingest("\xEF\xBB\xBF" + clean_text_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Comparable(Path("plateaus.json")), Comparable(Base("plateaus.json")));
}

TEST_F(BadInput, BomAndCrlfInLogAndPlanGiveTheSamePlateaus) {
  std::string plan = plan_text_;
  std::string crlf_plan;
  for (char c : plan) crlf_plan += c == '\n' ? std::string("\r\n") : std::string(1, c);
  const CommandResult r =
      Ingest("\xEF\xBB\xBF" + clean_.Format("\r\n"), "\xEF\xBB\xBF" + crlf_plan);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Comparable(Path("plateaus.json")), Comparable(Base("plateaus.json")));
}

// An artifact re-saved by a Windows editor (byte order mark, CRLF) is the
// same artifact.
TEST_F(BadInput, ArtifactWithBomAndCrlfGivesTheSameFit) {
  std::string text = "\xEF\xBB\xBF";
  for (char c : Slurp(Base("plateaus.json")))
    text += c == '\n' ? std::string("\r\n") : std::string(1, c);
  WriteText(Path("plateaus.json"), text);
  const CommandResult r = RunChambercal("fit " + Path("plateaus.json") + " -o " + Path("fit.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(Slurp(Path("fit.json")) == Slurp(Base("fit.json"))) << "fit.json differs";
}

TEST_F(BadInput, GzipGivesTheSamePlateaus) {
  WriteText(Path("log.csv.gz"), Gzip(clean_text_));
  const CommandResult r = RunChambercal("ingest " + Path("log.csv.gz") + " --plan " +
                                        Base("sim/plan.csv") + " -o " + Path("plateaus.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Comparable(Path("plateaus.json")), Comparable(Base("plateaus.json")));
}

// ------------------------------------------------------------ metadata

TEST_F(BadInput, ImplausibleGravityInMetadata) {
  CsvLog log = clean_;
  bool found = false;
  for (auto& l : log.preamble) {
    if (l.rfind("# gravity_mps2:", 0) == 0) l = "# gravity_mps2: 98.0665", found = true;
  }
  ASSERT_TRUE(found);
  ExpectLogError(log.Format(), "metadata 'gravity_mps2': gravity 98.0665 m/s^2 is not on Earth",
                 ": ");
}

TEST_F(BadInput, RateMetadataThatIsNotANumber) {
  CsvLog log = clean_;
  for (auto& l : log.preamble) {
    if (l.rfind("# rate_hz:", 0) == 0) l = "# rate_hz: fast";
  }
  ExpectLogError(log.Format(), "metadata 'rate_hz' is 'fast', expected a positive number", ": ");
}

// A '# sensor:' line naming no shipped profile (found by fuzz/ingest_fuzzer,
// with bytes inserted into the name): an input error located at the log,
// listing the known profiles.
TEST_F(BadInput, UnknownSensorProfileInMetadata) {
  CsvLog log = clean_;
  bool found = false;
  for (auto& l : log.preamble) {
    if (l.rfind("# sensor:", 0) == 0) l = "# sensor: adxl34\xff\xfe" "5_itg3200", found = true;
  }
  ASSERT_TRUE(found);
  ExpectLogError(log.Format(), "metadata 'sensor': unknown sensor profile 'adxl34", ": ");
}

// A Latin-1 metadata line (not UTF-8) is no reason to fail: the artifact is
// written with U+FFFD for the invalid byte and the same plateaus.
TEST_F(BadInput, Latin1MetadataIsWritten) {
  CsvLog log = clean_;
  log.preamble.insert(log.preamble.begin() + 1, "# operator: M\xfcller");
  const CommandResult r = Ingest(log.Format());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  Json got = Comparable(Path("plateaus.json"));
  EXPECT_EQ(got["metadata"]["operator"], "M\xEF\xBF\xBDller");
  got["metadata"].erase("operator");
  EXPECT_EQ(got, Comparable(Base("plateaus.json")));
}

// ------------------------------------------------------------ not a text log

TEST_F(BadInput, BinaryGarbage) {
  std::mt19937 rng(7);
  std::string bytes(4096, '\0');
  for (char& c : bytes) c = static_cast<char>(rng());
  bytes[0] = 'x';  // not a compression magic number
  const CommandResult r = Ingest(bytes);
  ExpectError(r, kInputExit, "input", "binary data", Path("log.csv") + ":");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, NulByteInARow) {
  CsvLog log = clean_;
  const size_t i = log.rows.size() / 2;
  log.SetField(i, "gx", std::string("1\0", 2) + "2");
  ExpectLogError(log.Format(), "binary data (byte 0x00) in column 6 ('gx')",
                 Loc(log.LineOf(i), ColumnOf(log.rows[i], 5)));
}

TEST_F(BadInput, TenMegabyteSingleLine) {
  std::string line;
  line.reserve(10 << 20);
  while (line.size() < (10u << 20)) line += "1234567,";
  const CommandResult r = Ingest(line);
  ExpectError(r, kInputExit, "input", "line is longer than 1048576 bytes", Path("log.csv") + ":1:");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, TenMegabyteLineAfterTheHeader) {
  CsvLog log = clean_;
  const size_t i = 500;
  log.rows[i] = std::string(10 << 20, '7');
  ExpectLogError(log.Format(), "line is longer than 1048576 bytes",
                 ":" + std::to_string(log.LineOf(i)) + ":1: ");
}

TEST_F(BadInput, TruncatedGzip) {
  const std::string gz = Gzip(clean_text_);
  WriteText(Path("log.csv.gz"), gz.substr(0, gz.size() / 2));
  const CommandResult r = RunChambercal("ingest " + Path("log.csv.gz") + " --plan " +
                                        Base("sim/plan.csv") + " -o " + Path("plateaus.json"));
  ExpectError(r, kInputExit, "input", "gzip data is damaged or truncated", Path("log.csv.gz"));
  ExpectNoOutput(Path("plateaus.json"));
}

// A bad row early in a gzip log that is also cut short: the damage is the
// error (it may have garbled the row: deflate has no check before the end),
// and it names the row, whatever the read block size (the fuzzer once found
// large blocks losing the rows decompressed before the damage).
TEST_F(BadInput, TruncatedGzipReportsTheDamageAndTheEarlierBadRowForEveryBlockSize) {
  CsvLog log = clean_;
  const size_t i = 5;
  log.SetField(i, "ax", "12a");
  const std::string gz = Gzip(log.Format());
  WriteText(Path("log.csv.gz"), gz.substr(0, gz.size() / 2));
  for (const char* block : {"", " --block-mib 0.004", " --block-mib 0.05 --threads 2"}) {
    SCOPED_TRACE(block);
    const CommandResult r =
        RunChambercal("ingest " + Path("log.csv.gz") + " --plan " + Base("sim/plan.csv") + " -o " +
                      Path("plateaus.json") + block);
    ExpectError(r, kInputExit, "input",
                "gzip data is damaged or truncated: unexpected end of file; the text before the "
                "damage may be garbled too (line " +
                    std::to_string(log.LineOf(i)) +
                    ": column 3 ('ax'): '12a' is not a finite number)",
                Path("log.csv.gz") + ": ");
    ExpectNoOutput(Path("plateaus.json"));
  }
}

TEST_F(BadInput, OtherCompression) {
  const CommandResult r = Ingest(std::string("\x28\xb5\x2f\xfd", 4) + "0123456789");
  ExpectError(r, kInputExit, "input", "log is compressed with zstd", Path("log.csv") + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

// ------------------------------------------------------------ pose plan

TEST_F(BadInput, PlanWithNonUnitUpVector) {
  std::string plan =
      "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n"
      "0,0,0,1,0,0,0\n"
      "1,1,1,0,0,0,0\n";
  const CommandResult r = Ingest(clean_text_, plan);
  ExpectError(r, kInputExit, "input", "up vector of pose 1 has norm 1.4142135623730951, expected 1",
              Path("plan.csv") + ":3:3: ");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, PlanWithDuplicateId) {
  const auto lines = testing::SplitLines(plan_text_);
  const CommandResult r2 = Ingest(clean_text_, plan_text_ + lines[3] + "\n");
  ExpectError(r2, kInputExit, "input", "pose id 2 appears twice",
              Path("plan.csv") + ":" + std::to_string(lines.size() + 1) + ":1: ");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, PlanWithWrongHeader) {
  std::string plan = plan_text_;
  plan.replace(plan.find("up_y"), 4, "upy");
  const CommandResult r = Ingest(clean_text_, plan);
  ExpectError(r, kInputExit, "input", "pose plan column 3 is 'upy', expected 'up_y'",
              Path("plan.csv") + ":1:");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, EmptyPlan) {
  const CommandResult r = Ingest(clean_text_, "");
  ExpectError(r, kInputExit, "input", "pose plan is empty", Path("plan.csv"));
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, PlanWithNonNumericRate) {
  std::string plan = "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n0,0,0,1,0,fast,0\n";
  const CommandResult r = Ingest(clean_text_, plan);
  ExpectError(r, kInputExit, "input", "field 'rate_y_dps' is not a finite number: 'fast'",
              Path("plan.csv") + ":2:11: ");
  ExpectNoOutput(Path("plateaus.json"));
}

// ------------------------------------------------------------ poses that cannot determine the
// model

TEST_F(BadInput, TooFewPoses) {
  // Poses +x, +y, +z only (the training half of the even/odd split gets 0, 2, 4):
  // three directions and no rate: twelve parameters cannot follow.
  const CommandResult ri = Ingest(KeepPoses({0, 2, 4}));
  ASSERT_EQ(ri.exit_code, 0) << "ingest must accept a valid log with few poses: " << ri.err;
  const CommandResult r = RunChambercal("fit " + Path("plateaus.json") + " -o " + Path("fit.json"));
  ExpectError(r, kNumericalExit, "numerical", "training poses cannot determine 12 parameters");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, CoplanarPoses) {
  // Only the poses whose up vector has no z component (+-x, +-y faces static
  // and turning, the +-(x+y) edges): k_z and b_z of the accelerometer are not
  // determined.
  const CommandResult ri = Ingest(KeepPoses({0, 1, 2, 3, 6, 7, 8, 9, 20, 21}));
  ASSERT_EQ(ri.exit_code, 0) << ri.err;
  const CommandResult r = RunChambercal("fit " + Path("plateaus.json") + " -o " + Path("fit.json"));
  ExpectError(r, kNumericalExit, "numerical", "lie in one plane (normal +z)");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, SinglePlateauCannotMakeATemperatureModel) {
  Json fit = Json::parse(Slurp(Base("fit.json")));
  fit["plateaus"].erase(1);
  const CommandResult r =
      RunChambercal("thermal " + WriteJson("fit.json", fit) + " -o " + Path("model.json"));
  ExpectError(r, kInputExit, "input", "plateau");
  ExpectNoOutput(Path("model.json"));
}

// ------------------------------------------------------------ artifacts

TEST_F(BadInput, UnknownArtifactVersion) {
  Json j = Json::parse(Slurp(Base("plateaus.json")));
  j["format"] = "chambercal/plateaus/99";
  const std::string in = WriteJson("plateaus_v99.json", j);
  const CommandResult r = RunChambercal("fit " + in + " -o " + Path("fit.json"));
  ExpectError(r, kInputExit, "input",
              "unsupported version 'chambercal/plateaus/99', this build reads "
              "chambercal/plateaus/1",
              in + ": ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, FitArtifactPassedToFit) {
  const CommandResult r = RunChambercal("fit " + Base("fit.json") + " -o " + Path("fit.json"));
  ExpectError(r, kInputExit, "input",
              "artifact is 'chambercal/fit/1', this stage reads chambercal/plateaus",
              Base("fit.json") + ": ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, PlateausArtifactPassedToThermal) {
  const CommandResult r =
      RunChambercal("thermal " + Base("plateaus.json") + " -o " + Path("model.json"));
  ExpectError(r, kInputExit, "input",
              "artifact is 'chambercal/plateaus/1', this stage reads chambercal/fit",
              Base("plateaus.json") + ": ");
  ExpectNoOutput(Path("model.json"));
}

TEST_F(BadInput, LogPassedAsArtifact) {
  const CommandResult r = RunChambercal("fit " + Base("sim/log.csv") + " -o " + Path("fit.json"));
  // The first byte ('#' of the metadata) is where it stops being JSON.
  ExpectError(r, kInputExit, "input", "not valid JSON", Base("sim/log.csv") + ":1:1: ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, TruncatedArtifact) {
  const std::string text = Slurp(Base("fit.json"));
  const std::string cut = text.substr(0, text.size() / 2);
  WriteText(Path("cut.json"), cut);
  const CommandResult r =
      RunChambercal("thermal " + Path("cut.json") + " -o " + Path("model.json"));
  // The error is at the end of the text, or at the start of the string or
  // number cut there: on the last line.
  const auto lines = std::count(cut.begin(), cut.end(), '\n') + 1;
  ExpectError(r, kInputExit, "input", "not valid JSON",
              Path("cut.json") + ":" + std::to_string(lines) + ":");
  ExpectNoOutput(Path("model.json"));
}

TEST_F(BadInput, ArtifactWithMissingField) {
  Json j = Json::parse(Slurp(Base("plateaus.json")));
  j.erase("gravity_mps2");
  const std::string in = WriteJson("p.json", j);
  const CommandResult r = RunChambercal("fit " + in + " -o " + Path("fit.json"));
  ExpectError(r, kInputExit, "input", "malformed artifact", in + ": ");
  ExpectError(r, kInputExit, "input", "gravity_mps2", in + ": ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, ArtifactWithOverflowingNumber) {
  // 1e999 is valid JSON syntax but no double: an input error, not a crash or
  // an internal error.
  std::string text = Slurp(Base("plateaus.json"));
  const size_t at = text.find("\"gravity_mps2\": ");
  ASSERT_NE(at, std::string::npos);
  const size_t v = at + std::string("\"gravity_mps2\": ").size();
  text.replace(v, text.find_first_of(",\n", v) - v, "1e999");
  WriteText(Path("p.json"), text);
  const CommandResult r = RunChambercal("fit " + Path("p.json") + " -o " + Path("fit.json"));
  // Located at the number.
  const auto line = std::count(text.begin(), text.begin() + static_cast<long>(v), '\n') + 1;
  const size_t column = v - text.rfind('\n', v - 1);
  ExpectError(r, kInputExit, "input", "1e999",
              Path("p.json") + ":" + std::to_string(line) + ":" + std::to_string(column) + ": ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, ArtifactWithHugeIntegerField) {
  // A pose id that does not fit an int must be refused, not wrapped around.
  Json j = Json::parse(Slurp(Base("plateaus.json")));
  j["plateaus"][0]["poses"][0]["pose"] = 4294967296.0 * 1e10;
  const std::string in = WriteJson("p.json", j);
  const CommandResult r = RunChambercal("fit " + in + " -o " + Path("fit.json"));
  ExpectError(r, kInputExit, "input", "pose", in + ": ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, ArtifactPoseNotInItsPlan) {
  Json j = Json::parse(Slurp(Base("plateaus.json")));
  j["plateaus"][1]["poses"][3]["pose"] = 77;
  const std::string in = WriteJson("p.json", j);
  const CommandResult r = RunChambercal("fit " + in + " -o " + Path("fit.json"));
  ExpectError(r, kInputExit, "input", "pose id 77, which is not in the pose plan");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, ArtifactPlanWithNonUnitUpVector) {
  // plateaus.json carries the plan; an up vector of norm 2 would double the
  // gravity the fit assumes for that pose: refused when read.
  Json j = Json::parse(Slurp(Base("plateaus.json")));
  j["pose_plan"][4]["up"] = Json::array({0.0, 0.0, 2.0});
  const std::string in = WriteJson("p.json", j);
  const CommandResult r = RunChambercal("fit " + in + " -o " + Path("fit.json"));
  ExpectError(r, kInputExit, "input", "up vector of pose 4", in + ": ");
  ExpectNoOutput(Path("fit.json"));
}

TEST_F(BadInput, ModelWithInconsistentPolynomial) {
  Json j = Json::parse(Slurp(Base("model.json")));
  j["accel"]["k_x"]["order"] = 5;
  const std::string in = WriteJson("m.json", j);
  const CommandResult r =
      RunChambercal("export " + in + " --format json -o " + Path("export.json"));
  ExpectError(r, kInputExit, "input", "accel.k_x: order, coefficients and covariance disagree",
              in + ": ");
  ExpectNoOutput(Path("export.json"));
}

// ------------------------------------------------------------ files

TEST_F(BadInput, MissingLog) {
  const CommandResult r = RunChambercal("ingest " + Path("nope.csv") + " --plan " +
                                        Base("sim/plan.csv") + " -o " + Path("plateaus.json"));
  ExpectError(r, kIoExit, "io", "cannot open log: No such file or directory",
              Path("nope.csv") + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, LogIsAFolder) {
  const CommandResult r = RunChambercal("ingest " + dir_.path().string() + " --plan " +
                                        Base("sim/plan.csv") + " -o " + Path("plateaus.json"));
  ExpectError(r, kIoExit, "io", "is a folder", dir_.path().string() + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

// A file that opens but cannot be read (as root, mode 000 does not stop
// reading, so the kernel's /proc/self/mem stands in: open succeeds, read fails).
std::string UnreadableFile(const TempDir& dir) {
  if (::geteuid() == 0) return "/proc/self/mem";
  const std::string p = dir.File("unreadable.csv");
  WriteText(p, "x\n");
  std::filesystem::permissions(p, std::filesystem::perms::none);
  return p;
}

TEST_F(BadInput, UnreadableLog) {
  const std::string in = UnreadableFile(dir_);
  const CommandResult r = RunChambercal("ingest " + in + " --plan " + Base("sim/plan.csv") +
                                        " -o " + Path("plateaus.json"));
  ExpectError(r, kIoExit, "io", "", in + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, UnreadablePlan) {
  const std::string in = UnreadableFile(dir_);
  const CommandResult r = RunChambercal("ingest " + Base("sim/log.csv") + " --plan " + in + " -o " +
                                        Path("plateaus.json"));
  ExpectError(r, kIoExit, "io", "", in + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, UnreadableArtifact) {
  const std::string in = UnreadableFile(dir_);
  const CommandResult r = RunChambercal("thermal " + in + " -o " + Path("model.json"));
  ExpectError(r, kIoExit, "io", "", in + ": ");
  ExpectNoOutput(Path("model.json"));
}

TEST_F(BadInput, MissingPlan) {
  const CommandResult r = RunChambercal("ingest " + Base("sim/log.csv") + " --plan " +
                                        Path("nope.csv") + " -o " + Path("plateaus.json"));
  ExpectError(r, kIoExit, "io", "cannot open", Path("nope.csv") + ": ");
  ExpectNoOutput(Path("plateaus.json"));
}

TEST_F(BadInput, MissingArtifact) {
  const CommandResult r = RunChambercal("fit " + Path("nope.json") + " -o " + Path("fit.json"));
  ExpectError(r, kIoExit, "io", "cannot open", Path("nope.json") + ": ");
  ExpectNoOutput(Path("fit.json"));
}

// The output folder cannot be written: it is a regular file (works as root
// too, unlike permissions).
TEST_F(BadInput, UnwritableOutputFolderIngest) {
  WriteText(Path("file"), "x");
  const std::string out = Path("file") + "/plateaus.json";
  const CommandResult r = RunChambercal("ingest " + Base("sim/log.csv") + " --plan " +
                                        Base("sim/plan.csv") + " -o " + out);
  ExpectError(r, kIoExit, "io", "cannot create output file", out + ": ");
  EXPECT_EQ(Slurp(Path("file")), "x");
  EXPECT_TRUE(testing::AtomicTemporaries(dir_.path(), "plateaus.json").empty());
}

TEST_F(BadInput, UnwritableOutputFolderFit) {
  const std::string out = Path("missing/folder/fit.json");
  const CommandResult r = RunChambercal("fit " + Base("plateaus.json") + " -o " + out);
  ExpectError(r, kIoExit, "io", "cannot create output file", out + ": ");
  EXPECT_FALSE(std::filesystem::exists(Path("missing")));
  EXPECT_TRUE(testing::AtomicTemporaries(dir_.path(), "fit.json").empty());
}

TEST_F(BadInput, OutputIsAFolderThermal) {
  std::filesystem::create_directories(Path("model.json"));
  const CommandResult r =
      RunChambercal("thermal " + Base("fit.json") + " -o " + Path("model.json"));
  ExpectError(r, kIoExit, "io", "", Path("model.json") + ": ");
  EXPECT_TRUE(std::filesystem::is_directory(Path("model.json")));
  EXPECT_TRUE(testing::AtomicTemporaries(dir_.path(), "model.json").empty());
}

TEST_F(BadInput, MissingOutputOption) {
  const CommandResult r = RunChambercal("fit " + Base("plateaus.json"));
  ExpectError(r, kUsageExit, "usage", "--output is required");
  EXPECT_TRUE(std::filesystem::is_empty(dir_.path()));
}

// ------------------------------------------------------------ writers refuse NaN and Inf

// Every artifact writer, given one non-finite number anywhere, must throw
// kNumerical naming the JSON pointer and leave neither the file nor a
// temporary: an artifact never carries NaN or Inf (JSON has no NaN; a "null"
// would read back as garbage or fail far from the cause).
class NonFiniteWrite : public ::testing::Test {
 protected:
  template <typename Artifact, typename Writer>
  void ExpectRefused(const Artifact& a, Writer write, const std::string& pointer) {
    const std::string path = dir_.File("artifact.json");
    try {
      write(a, path);
      ADD_FAILURE() << "non-finite value at " << pointer << " was written";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kNumerical) << e.what();
      EXPECT_NE(std::string(e.what()).find("non-finite number at " + pointer), std::string::npos)
          << e.what();
    }
    ExpectNoOutput(path);
  }
  TempDir dir_;
  const double nan_ = std::numeric_limits<double>::quiet_NaN();
  const double inf_ = std::numeric_limits<double>::infinity();
};

PlateausArtifact SmallPlateaus() {
  PlateausArtifact a;
  a.unit_id = "u";
  a.gravity_mps2 = 9.8;
  a.plan = DefaultPosePlan(100);
  Plateau p;
  p.direction = PlateauDirection::kFirst;
  PoseStats s;
  s.pose = 0;
  s.n_samples = 10;
  p.poses.push_back(s);
  a.plateaus.push_back(p);
  a.trace_t_s = {0, 1};
  a.trace_temp_c = {20, 20};
  return a;
}

FitArtifact SmallFit() {
  FitArtifact a;
  a.unit_id = "u";
  a.gravity_mps2 = 9.8;
  PlateauFit p;
  p.direction = PlateauDirection::kFirst;
  p.sensor[0].status = p.sensor[1].status = "converged";
  PoseResidual r;
  r.pose = 0;
  p.sensor[0].residuals.push_back(r);
  a.plateaus.push_back(p);
  return a;
}

ThermalModel SmallModel() {
  ThermalModel m;
  m.unit_id = "u";
  m.criterion = "aicc";
  for (auto& sensor : m.params) {
    for (auto& p : sensor) {
      p.order = 1;
      p.coeffs = {1, 0};
      p.covariance = Eigen::Matrix2d::Identity();
      p.dof = 1;
    }
  }
  return m;
}

TruthArtifact SmallTruth() {
  TruthArtifact t;
  t.gravity_mps2 = 9.8;
  t.rate_hz = 100;
  t.plateaus.resize(1);
  t.plateaus[0].params = {ParamVector::Ones(), ParamVector::Ones()};
  return t;
}

TEST_F(NonFiniteWrite, CleanArtifactsAreWritten) {
  // The fixtures themselves are valid, so the refusals below are caused by
  // the one value each test breaks.
  WritePlateaus(SmallPlateaus(), dir_.File("p.json"));
  WriteFit(SmallFit(), dir_.File("f.json"));
  WriteModel(SmallModel(), dir_.File("m.json"));
  WriteTruth(SmallTruth(), dir_.File("t.json"));
  EXPECT_EQ(ReadPlateaus(dir_.File("p.json")).plateaus.size(), 1u);
  EXPECT_EQ(ReadFit(dir_.File("f.json")).plateaus.size(), 1u);
  EXPECT_EQ(ReadModel(dir_.File("m.json")).params[1][11].coeffs.size(), 2u);
  EXPECT_EQ(ReadTruth(dir_.File("t.json")).plateaus.size(), 1u);
}

TEST_F(NonFiniteWrite, Plateaus) {
  {
    PlateausArtifact a = SmallPlateaus();
    a.plateaus[0].poses[0].mean[1][2] = nan_;
    ExpectRefused(a, WritePlateaus, "/plateaus/0/poses/0/gyro_mean/2");
  }
  {
    PlateausArtifact a = SmallPlateaus();
    a.plateaus[0].poses[0].cov[0](1, 0) = inf_;
    ExpectRefused(a, WritePlateaus, "/plateaus/0/poses/0/accel_cov/1/0");
  }
  {
    PlateausArtifact a = SmallPlateaus();
    a.trace_temp_c[1] = -inf_;
    ExpectRefused(a, WritePlateaus, "/trace/temp_c/1");
  }
  {
    PlateausArtifact a = SmallPlateaus();
    a.gravity_mps2 = nan_;
    ExpectRefused(a, WritePlateaus, "/gravity_mps2");
  }
  {
    PlateausArtifact a = SmallPlateaus();
    a.plan.poses[5].up[0] = nan_;
    ExpectRefused(a, WritePlateaus, "/pose_plan/5/up/0");
  }
}

TEST_F(NonFiniteWrite, Fit) {
  {
    FitArtifact a = SmallFit();
    a.plateaus[0].sensor[1].params[7] = nan_;
    ExpectRefused(a, WriteFit, "/plateaus/0/gyro/params/alpha_xz");
  }
  {
    FitArtifact a = SmallFit();
    a.plateaus[0].sensor[0].covariance(3, 4) = inf_;
    ExpectRefused(a, WriteFit, "/plateaus/0/accel/covariance/3/4");
  }
  {
    FitArtifact a = SmallFit();
    a.plateaus[0].sensor[0].residuals[0].residual_si[1] = nan_;
    ExpectRefused(a, WriteFit, "/plateaus/0/accel/residuals/0/residual_si/1");
  }
  {
    FitArtifact a = SmallFit();
    a.plateaus[0].temp_c = -inf_;
    ExpectRefused(a, WriteFit, "/plateaus/0/temp_c");
  }
}

TEST_F(NonFiniteWrite, Model) {
  {
    ThermalModel m = SmallModel();
    m.params[0][4].coeffs[1] = nan_;
    ExpectRefused(m, WriteModel, "/accel/b_y/coeffs/1");
  }
  {
    ThermalModel m = SmallModel();
    m.params[1][0].covariance(0, 1) = inf_;
    ExpectRefused(m, WriteModel, "/gyro/k_x/covariance/0/1");
  }
  {
    ThermalModel m = SmallModel();
    m.t_max_c = nan_;
    ExpectRefused(m, WriteModel, "/valid_temp_c/1");
  }
}

TEST_F(NonFiniteWrite, Truth) {
  {
    TruthArtifact t = SmallTruth();
    t.coeffs[1][2][3] = nan_;
    ExpectRefused(t, WriteTruth, "/gyro/coeffs/k_z/3");
  }
  {
    TruthArtifact t = SmallTruth();
    t.plateaus[0].params[0][0] = inf_;
    ExpectRefused(t, WriteTruth, "/plateaus/0/accel/k_x");
  }
}

// A NaN reaching a writer leaves the previous version of the target intact.
TEST_F(NonFiniteWrite, PreviousTargetSurvives) {
  const std::string path = dir_.File("fit.json");
  WriteFit(SmallFit(), path);
  const std::string before = Slurp(path);
  FitArtifact a = SmallFit();
  a.gravity_mps2 = nan_;
  EXPECT_THROW(WriteFit(a, path), Error);
  EXPECT_EQ(Slurp(path), before);
  EXPECT_TRUE(testing::AtomicTemporaries(dir_.path(), "fit.json").empty());
}

}  // namespace
}  // namespace chambercal
