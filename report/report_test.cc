#include "report/report.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>

#include <algorithm>
#include <filesystem>
#include <regex>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/sha256.h"
#include "report/document.h"
#include "report/html_page.h"
#include "report/staging_dir.h"
#include "report/testing/synthetic.h"
#include "tests/temp_dir.h"

namespace chambercal::report {
namespace {
namespace fs = std::filesystem;

using chambercal::testing::TempDir;

ReportOptions TestOptions() {
  ReportOptions o;
  o.use_profile = false;  // independent of the shipped profiles
  o.dpi = 60;             // small PNGs keep the tests fast
  return o;
}

std::set<std::string> Listing(const std::string& dir) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
  return names;
}

// src="..." and href="..." values of a page (a plain scan: std::regex
// recurses per character and overflows the stack on long data URIs).
std::vector<std::string> References(const std::string& html) {
  std::vector<std::string> refs;
  for (const std::string attr : {" src=\"", " href=\""}) {
    size_t pos = 0;
    while ((pos = html.find(attr, pos)) != std::string::npos) {
      pos += attr.size();
      const size_t end = html.find('"', pos);
      if (end == std::string::npos) break;
      refs.push_back(html.substr(pos, end - pos));
      pos = end;
    }
  }
  return refs;
}

int PdfPageCount(const std::string& pdf) {
  const std::regex re(R"(/Type\s*/Page[^s])");
  return static_cast<int>(
      std::distance(std::sregex_iterator(pdf.begin(), pdf.end(), re), std::sregex_iterator()));
}

TEST(WriteReport, WritesEveryFileAndLeavesNoTemporaryFolder) {
  TempDir tmp;
  testing::SyntheticOptions so;
  so.not_converged_plateau = 5;
  const auto u = testing::MakeSyntheticUnit(so);
  const std::string out = tmp.File("unit/report");
  const ReportSummary s = WriteReport(TestOptions(), u.plateaus, u.fit, u.model, out);

  // Only the report folder beside it: the staging folder was renamed.
  EXPECT_EQ(Listing(tmp.File("unit")), (std::set<std::string>{"report"}));
  const std::set<std::string> expected = {".chambercal-report",
                                          "index.html",
                                          "datasheet.pdf",
                                          "temperature_profile.png",
                                          "compensation.png",
                                          "accel_sensitivity.png",
                                          "accel_bias.png",
                                          "accel_misalignment.png",
                                          "gyro_sensitivity.png",
                                          "gyro_bias.png",
                                          "gyro_misalignment.png",
                                          "residuals.png",
                                          "allan.png"};
  EXPECT_EQ(Listing(out), expected);
  std::set<std::string> summary_files(s.files.begin(), s.files.end());
  summary_files.insert(".chambercal-report");
  EXPECT_EQ(summary_files, expected);
  for (const auto& f : s.files) EXPECT_GT(fs::file_size(out + "/" + f), 1000u) << f;

  // Every link and image of the page resolves inside the folder.
  const std::string html = ReadFile(out + "/index.html");
  const auto refs = References(html);
  EXPECT_GE(refs.size(), 11u);  // 10 figures + the PDF
  for (const std::string& r : refs) {
    EXPECT_EQ(r.find("://"), std::string::npos) << r;  // nothing from the network
    EXPECT_TRUE(fs::exists(out + "/" + r)) << r;
  }
  EXPECT_NE(html.find("datasheet.pdf"), std::string::npos);

  // The PDF: multi-page, page count as reported.
  const std::string pdf = ReadFile(out + "/datasheet.pdf");
  EXPECT_EQ(pdf.rfind("%PDF-", 0), 0u);
  EXPECT_GE(s.pdf_pages, 5);
  EXPECT_EQ(PdfPageCount(pdf), s.pdf_pages);

  // The non-converged plateau is a failure, visible in the verdict and page.
  EXPECT_FALSE(s.pass);
  EXPECT_EQ(s.plateaus, 9);
  EXPECT_EQ(s.plateaus_not_converged, 1);
  EXPECT_NE(html.find("class=\"badge fail\""), std::string::npos);
  EXPECT_NE(html.find("NOT CONVERGED: maximum iterations reached (100)"), std::string::npos);
  EXPECT_NE(s.BriefReport().find("report IMU-0042: FAIL"), std::string::npos);
}

TEST(WriteReport, GoodUnitPasses) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.write_pdf = false;
  const ReportSummary s = WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("r"));
  EXPECT_TRUE(s.pass) << s.BriefReport();
  EXPECT_EQ(s.checks_failed, 0);
  EXPECT_FALSE(fs::exists(tmp.File("r/datasheet.pdf")));
  const std::string html = ReadFile(tmp.File("r/index.html"));
  EXPECT_NE(html.find("class=\"badge pass\""), std::string::npos);
  EXPECT_EQ(html.find("datasheet.pdf"), std::string::npos);
}

// Skipped log lines get a row in the test conditions (counts, the pose
// runs around them, the lines listed); without them there is no such row.
TEST(WriteReport, BadLogLinesRowOnlyWhenLinesWereSkipped) {
  TempDir tmp;
  auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.write_pdf = false;
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("a"));
  EXPECT_EQ(ReadFile(tmp.File("a/index.html")).find("Bad log lines"), std::string::npos);
  u.plateaus.summary.bad_rows = {{"not_a_number", 2}, {"too_few_fields", 1}};
  u.plateaus.summary.bad_rows_listed = {{"log.csv", 120, 14, "too_few_fields", "row has 4"},
                                        {"log.csv", 900, 7, "not_a_number", "'x'"}};
  u.plateaus.plateaus[0].poses[1].bad_rows = 2;
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("b"));
  EXPECT_NE(ReadFile(tmp.File("b/index.html"))
                .find("Bad log lines</td><td>3 not read (not_a_number 2, too_few_fields 1; "
                      "log.csv:120:14 too_few_fields, log.csv:900:7 not_a_number, ...); 1 pose "
                      "runs kept around skipped lines</td>"),
            std::string::npos);
}

// Pose runs ingest left out get a count row and one row each in the test
// conditions; without them there is no such row.
TEST(WriteReport, LeftOutPoseRowsOnlyWhenPosesWereLeftOut) {
  TempDir tmp;
  auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.write_pdf = false;
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("a"));
  EXPECT_EQ(ReadFile(tmp.File("a/index.html")).find("Poses left out"), std::string::npos);
  ExcludedPose e;
  e.reason = PoseExclusion::kClipped;
  e.plateau = 0;
  e.pose = 6;
  e.t_start_s = 948;
  e.t_end_s = 952;
  e.clipped = {{"gx", 28750}};
  u.plateaus.summary.excluded_poses = {e};
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("b"));
  const std::string html = ReadFile(tmp.File("b/index.html"));
  const size_t count = html.find("Poses left out</td>"), row = html.find("Left out: clipped</td>");
  ASSERT_NE(count, std::string::npos);
  ASSERT_NE(row, std::string::npos);
  // The value cell follows its item cell.
  EXPECT_NE(html.substr(count, 80).find(">1 pose run (clipped 1)</td>"), std::string::npos);
  EXPECT_NE(html.substr(row, 120).find(">plateau 0 pose 6 (t 948.0-952.0 s): clipped gx 28750<"),
            std::string::npos);
}

// The aging figure appears only with two or more calibrations in the
// history, and draws the parameter that moved beyond the 3 sigma lines.
TEST(WriteReport, AgingFigureOnlyWithEarlierCalibrations) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.write_pdf = false;
  o.aging.dates = {"2026-01-10"};
  o.aging.series = {{"accel.k_x", {256.0}, {0.01}}};
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("a"));
  EXPECT_FALSE(std::filesystem::exists(tmp.File("a/aging.png")));
  o.aging.dates = {"2026-01-10", "2026-06-10", "2026-12-10"};
  o.aging.series = {{"accel.k_x", {256.0, 256.01, 256.2}, {0.01, 0.01, 0.01}},
                    {"gyro.b_z", {3.0, 3.1, 2.9}, {0.2, 0.2, 0.2}}};
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("b"));
  EXPECT_TRUE(std::filesystem::exists(tmp.File("b/aging.png")));
  EXPECT_NE(ReadFile(tmp.File("b/index.html")).find("Aging: each sensitivity and bias"),
            std::string::npos);
}

// A leave-one-plateau-out RMS that was not computed (0, e.g. a joint model
// whose orders were chosen on the pose data) shows as a dash, never "0".
TEST(WriteReport, UncomputedLeaveOneOutRmsIsADash) {
  TempDir tmp;
  auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.write_pdf = false;
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("a"));
  const std::string before = ReadFile(tmp.File("a/index.html"));
  EXPECT_EQ(before.find("<td class=\"muted nw\">–</td></tr>"), std::string::npos);
  for (auto& sensor : u.model.params) {
    for (auto& p : sensor) p.loo_rms = 0;
  }
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("b"));
  const std::string after = ReadFile(tmp.File("b/index.html"));
  EXPECT_EQ(after.find(">0 ppm<"), std::string::npos);
  EXPECT_NE(after.find("<td class=\"muted nw\">–</td></tr>"), std::string::npos);
  EXPECT_NE(after.find("not computed"), std::string::npos);
}

TEST(WriteReport, EscapesEveryStringFromTheInput) {
  TempDir tmp;
  testing::SyntheticOptions so;
  so.unit_id = "<script>alert(1)</script>";
  so.sensor_profile = "\"><img src=x onerror=alert(2)>";
  so.metadata = {
      {"<b>key</b>", "value with \"double\" and 'single' quotes & <script>alert(3)</script>"},
      {"note", "bad UTF-8 \xFF\xFE here"}};
  auto u = testing::MakeSyntheticUnit(so);
  u.plateaus.summary.files = {"<iframe src=javascript:alert(4)>.csv"};
  u.plateaus.summary.rejected["<reason>"] = 3;
  u.fit.plateaus[1].sensor[0].status = "<i>status</i>";
  u.fit.plateaus[1].sensor[0].converged = false;
  ReportOptions o = TestOptions();
  o.plateaus_path = "in/'quote'.json";
  const std::string out = tmp.File("r");
  WriteReport(o, u.plateaus, u.fit, u.model, out);
  const std::string html = ReadFile(out + "/index.html");

  // No markup from the input survives: no script element at all, no
  // injected element, no attribute break-out.
  std::string lower = html;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  EXPECT_EQ(lower.find("<script"), std::string::npos);
  EXPECT_EQ(lower.find("<img src=x"), std::string::npos);
  EXPECT_EQ(lower.find("<iframe"), std::string::npos);
  EXPECT_EQ(lower.find("<b>key"), std::string::npos);
  EXPECT_EQ(lower.find("<i>status"), std::string::npos);
  EXPECT_EQ(lower.find("<reason>"), std::string::npos);
  // ... and the text is there, escaped.
  EXPECT_NE(html.find("&lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
  EXPECT_NE(html.find("&quot;&gt;&lt;img src=x onerror=alert(2)&gt;"), std::string::npos);
  EXPECT_NE(html.find("&quot;double&quot; and &#39;single&#39; quotes &amp; &lt;script&gt;"),
            std::string::npos);
  EXPECT_NE(html.find("in/&#39;quote&#39;.json"), std::string::npos);
  EXPECT_NE(html.find("bad UTF-8 \xEF\xBF\xBD\xEF\xBF\xBD here"), std::string::npos);
  // Every attribute value is one of ours.
  for (const std::string& r : References(html)) EXPECT_TRUE(fs::exists(out + "/" + r)) << r;
  // The PDF was rendered despite the invalid UTF-8 (cairo refuses it raw).
  EXPECT_EQ(ReadFile(out + "/datasheet.pdf").rfind("%PDF-", 0), 0u);
}

TEST(WriteReport, OutputIsDeterministic) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  const ReportOptions o = TestOptions();
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("a"));
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("b"));
  for (const std::string& f : Listing(tmp.File("a"))) {
    EXPECT_EQ(ReadFile(tmp.File("a/") + f), ReadFile(tmp.File("b/") + f)) << f;
  }
}

TEST(WriteReport, EmbeddedImagesMakeOneSelfContainedPage) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.embed_images = true;
  o.write_pdf = false;
  WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("r"));
  const std::string html = ReadFile(tmp.File("r/index.html"));
  int data_uris = 0;
  for (const std::string& r : References(html)) {
    EXPECT_EQ(r.rfind("data:image/png;base64,", 0), 0u) << r.substr(0, 40);
    ++data_uris;
  }
  EXPECT_EQ(data_uris, 10);
}

TEST(WriteReport, ReplacesAPreviousReportCompletely) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  const std::string out = tmp.File("r");
  WriteReport(TestOptions(), u.plateaus, u.fit, u.model, out);
  WriteFileAtomic(out + "/stale.txt", "from an older version");
  WriteReport(TestOptions(), u.plateaus, u.fit, u.model, out + "/");  // trailing slash too
  EXPECT_FALSE(fs::exists(out + "/stale.txt"));
  EXPECT_TRUE(fs::exists(out + "/index.html"));
  EXPECT_EQ(Listing(tmp.path()), (std::set<std::string>{"r"}));
}

TEST(WriteReport, RefusesToReplaceAFolderThatIsNotAReport) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  const std::string out = tmp.File("precious");
  MakeDirectories(out);
  WriteFileAtomic(out + "/thesis.tex", "years of work");
  try {
    WriteReport(TestOptions(), u.plateaus, u.fit, u.model, out);
    ADD_FAILURE() << "replaced a folder that is not a report";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kIo);
  }
  EXPECT_EQ(ReadFile(out + "/thesis.tex"), "years of work");
  EXPECT_EQ(Listing(tmp.path()), (std::set<std::string>{"precious"}));
}

TEST(WriteReport, RejectsArtifactsOfDifferentUnits) {
  TempDir tmp;
  auto u = testing::MakeSyntheticUnit();
  u.fit.unit_id = "IMU-0043";
  ReportOptions o = TestOptions();
  o.fit_path = "fit.json";
  try {
    WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("r"));
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_EQ(e.where().file, "fit.json");
  }
  EXPECT_FALSE(fs::exists(tmp.File("r")));
}

TEST(WriteReport, BadLimitsFileLeavesThePreviousReport) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  const std::string out = tmp.File("r");
  WriteReport(TestOptions(), u.plateaus, u.fit, u.model, out);
  const std::string before = ReadFile(out + "/index.html");
  WriteFileAtomic(tmp.File("limits.json"),
                  R"({"format": "chambercal/limits/1", "accel": {"typo_mg": 1}})");
  ReportOptions o = TestOptions();
  o.limits_path = tmp.File("limits.json");
  EXPECT_THROW(WriteReport(o, u.plateaus, u.fit, u.model, out), Error);
  EXPECT_EQ(ReadFile(out + "/index.html"), before);
  EXPECT_EQ(Listing(tmp.path()), (std::set<std::string>{"r", "limits.json"}));
}

TEST(WriteReport, LimitsFileDecidesTheVerdict) {
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  WriteFileAtomic(
      tmp.File("limits.json"),
      R"({"format": "chambercal/limits/1", "name": "strict", "gyro": {"bias_max_dps": 1}})");
  ReportOptions o = TestOptions();
  o.limits_path = tmp.File("limits.json");
  const ReportSummary s = WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("r"));
  EXPECT_FALSE(s.pass);  // synthetic gyro y bias is -2.4 °/s
  ASSERT_EQ(s.failed_checks.size(), 1u);
  EXPECT_NE(s.failed_checks[0].find("gyro: bias at 25.0 °C = -2.4 °/s"), std::string::npos)
      << s.failed_checks[0];
  EXPECT_EQ(s.limits_source, tmp.File("limits.json"));
}

TEST(WriteReport, UsesTheShippedProfileWhenAvailable) {
  const std::string dir = std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/profiles";
  if (!fs::exists(dir + "/mpu6050.json")) GTEST_SKIP() << "no shipped profiles";
  TempDir tmp;
  const auto u = testing::MakeSyntheticUnit();
  ReportOptions o = TestOptions();
  o.use_profile = true;
  o.profiles_dir = dir;
  o.write_pdf = false;
  const ReportSummary s = WriteReport(o, u.plateaus, u.fit, u.model, tmp.File("r"));
  EXPECT_NE(s.limits_source.find("mpu6050"), std::string::npos) << s.limits_source;
  EXPECT_TRUE(s.warnings.empty()) << s.warnings.front();
  // The page names the profile by name and content hash, not by the path of
  // the folder it was read from.
  const std::string html = ReadFile(tmp.File("r/index.html"));
  const std::string identity =
      "mpu6050 (sha256 " + Sha256Hex(ReadFile(dir + "/mpu6050.json")).substr(0, 16) + ")";
  EXPECT_NE(html.find(identity), std::string::npos);
  EXPECT_EQ(html.find(CHAMBERCAL_SOURCE_DIR), std::string::npos);
  EXPECT_EQ(html.find(dir), std::string::npos);
}

TEST(WriteReport, DegenerateInputsStillGiveACompleteReport) {
  TempDir tmp;
  auto u = testing::MakeSyntheticUnit();
  u.plateaus.plateaus.clear();
  u.plateaus.trace_t_s.clear();
  u.plateaus.trace_temp_c.clear();
  u.plateaus.summary = {};
  u.plateaus.metadata.clear();
  u.fit.plateaus.clear();
  u.model.t_min_c = u.model.t_max_c = 25;  // a single-temperature model
  for (auto& sensor : u.model.params) {
    for (ParamPolynomial& p : sensor) {
      p.order = 0;
      p.coeffs.resize(1);
      p.covariance = Eigen::MatrixXd::Zero(1, 1);
    }
  }
  const ReportSummary s = WriteReport(TestOptions(), u.plateaus, u.fit, u.model, tmp.File("r"));
  EXPECT_EQ(s.plateaus, 0);
  EXPECT_TRUE(fs::exists(tmp.File("r/index.html")));
  EXPECT_TRUE(fs::exists(tmp.File("r/datasheet.pdf")));
  EXPECT_FALSE(fs::exists(tmp.File("r/allan.png")));  // no noise statistics
  // Fit-based checks cannot be evaluated; the model-based ones still are.
  EXPECT_GT(s.checks_not_evaluated, 0);
  EXPECT_GT(s.checks_passed, 0);
}

TEST(StagingDirectory, AnUncommittedStagingFolderVanishesAndTheTargetStays) {
  TempDir tmp;
  const std::string target = tmp.File("r");
  MakeDirectories(target);
  WriteFileAtomic(target + "/" + kReportMarkerFile, "x");
  WriteFileAtomic(target + "/index.html", "old");
  {
    StagingDirectory staging(target);
    WriteFileAtomic(staging.File("index.html"), "half");
    EXPECT_EQ(Listing(tmp.path()).size(), 2u);  // target + staging
  }  // destroyed without Commit(): as if the run had failed
  EXPECT_EQ(ReadFile(target + "/index.html"), "old");
  EXPECT_EQ(Listing(tmp.path()), (std::set<std::string>{"r"}));
}

TEST(StagingDirectory, TheReportFolderHasTheUsualPermissions) {
  TempDir tmp;
  const mode_t old_mask = ::umask(022);
  const std::string target = tmp.File("r");
  {
    StagingDirectory staging(target);
    WriteFileAtomic(staging.File("index.html"), "page");
    staging.Commit();
  }
  ::umask(old_mask);
  const fs::perms p = fs::status(target).permissions();
  // 0777 less the umask 022, not mkdtemp()'s 0700.
  EXPECT_EQ(p & fs::perms::all, fs::perms(0755));
}

Cell TextCell(std::string text, CellClass cls = CellClass::kNormal) {
  Cell c;
  c.text = std::move(text);
  c.cls = cls;
  return c;
}

TEST(RenderHtmlTable, ShortCellsDoNotWrap) {
  Table t;
  t.header = {"Plateau", "Temp.", "Status"};
  t.rows.push_back({TextCell("0"), TextCell("-39.9 °C"), TextCell("converged", CellClass::kPass)});
  t.rows.push_back({TextCell("5"), TextCell("65.0 °C"),
                    TextCell("NOT CONVERGED: maximum iterations reached (100)", CellClass::kFail)});
  const std::string h = RenderHtmlTable(t);
  EXPECT_NE(h.find("<td class=\"nw\">-39.9 °C</td>"), std::string::npos) << h;
  EXPECT_NE(h.find("<td class=\"pass nw\">converged</td>"), std::string::npos) << h;
  // A long cell may wrap (24 characters counted as code points, not bytes).
  EXPECT_NE(h.find("<td class=\"fail\">NOT CONVERGED"), std::string::npos) << h;
  t.rows = {{TextCell("0.0303 (°/s)/√Hz ± 0.0001")}};  // 25 code points, 30 bytes
  EXPECT_NE(RenderHtmlTable(t).find("<td>0.0303"), std::string::npos);
  t.rows = {{TextCell("0.0303 (°/s)/√Hz ± 0.001")}};  // 24 code points
  EXPECT_NE(RenderHtmlTable(t).find("<td class=\"nw\">0.0303"), std::string::npos);
}

}  // namespace
}  // namespace chambercal::report
