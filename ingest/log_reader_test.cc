#include "ingest/log_reader.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <iostream>
#include <random>

#include "ingest/parse_block.h"
#include "ingest/test_util.h"

namespace chambercal::ingest {
namespace {

using testing::ExpectError;
using testing::TempDir;
using testing::WriteGzip;
using testing::WriteText;

const char* kSmallLog =
    "# format: chambercal-log/1\n"
    "# unit: u7\n"
    "# rate_hz: 100\n"
    "t,temp_c,ax,ay,az,gx,gy,gz,pose\n"
    "0.00,25.01,-1,2,16384,3,-4,5,-1\n"
    "0.01,25.02,-2,3,16385,4,-5,6,0\n"
    "0.02,25.03,1.5e2,-0.25,16386,5,-6,7,0\n";

// Appends the rows of the file to *rows (and their absolute lines to
// *lines), up to an error, which it throws.
void ReadInto(const std::string& path, const LogReaderOptions& options, std::vector<LogRow>* rows,
              std::vector<long long>* lines) {
  LogReader reader(path, options);
  while (const RowBatch* b = reader.Next()) {
    for (const LogRow& r : b->rows) {
      rows->push_back(r);
      if (lines) lines->push_back(b->first_line + r.line_in_block);
    }
  }
}

std::vector<LogRow> ReadAll(const std::string& path, LogReaderOptions options = {},
                            std::vector<long long>* lines = nullptr) {
  std::vector<LogRow> rows;
  ReadInto(path, options, &rows, lines);
  return rows;
}

void ExpectSameRows(const std::vector<LogRow>& a, const std::vector<LogRow>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].t, b[i].t) << i;
    ASSERT_EQ(a[i].temp_c, b[i].temp_c) << i;
    ASSERT_EQ(a[i].chamber_c, b[i].chamber_c) << i;
    ASSERT_EQ(a[i].pose, b[i].pose) << i;
    for (int k = 0; k < 6; ++k) ASSERT_EQ(a[i].v[k], b[i].v[k]) << i << " " << k;
  }
}

LogReaderOptions SingleThread() {
  LogReaderOptions o;
  o.threads = 1;
  return o;
}

TEST(LogReader, ReadsChambercalV1) {
  TempDir dir;
  WriteText(dir.File("a.csv"), kSmallLog);
  LogReader reader(dir.File("a.csv"), SingleThread());
  const LogHeader& h = reader.header();
  EXPECT_EQ(h.metadata.at("unit"), "u7");
  EXPECT_EQ(h.metadata.at("rate_hz"), "100");
  EXPECT_EQ(h.header_line, 4);
  EXPECT_TRUE(h.Has(Field::kPose));
  EXPECT_FALSE(h.Has(Field::kChamberC));
  const RowBatch* b = reader.Next();
  ASSERT_NE(b, nullptr);
  ASSERT_EQ(b->rows.size(), 3u);
  EXPECT_EQ(b->first_line, 5);
  EXPECT_EQ(b->rows[2].t, 0.02);
  EXPECT_EQ(b->rows[2].temp_c, 25.03);
  EXPECT_EQ(b->rows[2].v[0], 150.0);
  EXPECT_EQ(b->rows[2].v[1], -0.25);
  EXPECT_EQ(b->rows[1].pose, 0);
  EXPECT_EQ(b->rows[0].pose, -1);
  EXPECT_EQ(reader.Next(), nullptr);
}

// The fast path must give exactly std::from_chars' correctly rounded value.
TEST(LogReader, NumbersParseExactlyLikeFromChars) {
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<int> digits(1, 24), exp(-30, 30), coin(0, 3);
  for (int trial = 0; trial < 200000; ++trial) {
    std::string s;
    if (coin(rng) == 0) s += '-';
    const int n = digits(rng);
    const int dot = std::uniform_int_distribution<int>(0, n)(rng);
    for (int i = 0; i < n; ++i) {
      if (i == dot && i > 0) s += '.';
      s += static_cast<char>('0' + rng() % 10);
    }
    if (coin(rng) == 1) s += "e" + std::to_string(exp(rng));
    double want = 0, got = 0;
    const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), want);
    ASSERT_EQ(ec, std::errc()) << s;
    ASSERT_TRUE(ParseNumberExact(s, &got)) << s;
    ASSERT_EQ(std::memcmp(&want, &got, sizeof(double)), 0) << s << " " << want << " " << got;
  }
  double v = 0;
  EXPECT_TRUE(ParseNumberExact("+5", &v));
  EXPECT_EQ(v, 5);
  EXPECT_TRUE(ParseNumberExact(" 1e22 ", &v));
  EXPECT_EQ(v, 1e22);
  EXPECT_TRUE(ParseNumberExact("9007199254740993", &v));  // 2^53 + 1: rounds to even
  EXPECT_EQ(v, 9007199254740992.0);
  EXPECT_TRUE(ParseNumberExact(".5", &v));
  EXPECT_EQ(v, 0.5);
  EXPECT_TRUE(ParseNumberExact("5e-324", &v));
  EXPECT_GT(v, 0);
  for (const char* bad : {"", "-", ".", "1e400", "nan", "inf", "-inf", "1e", "1e+", "--1", "0x10",
                          "1,5", "1 2", "12x"}) {
    EXPECT_FALSE(ParseNumberExact(bad, &v)) << bad;
  }
}

// Whole lines through the reader (its per-line fast paths and the general
// path): every value equals from_chars of its field text, whatever the mix
// of short decimals, long or exponent numbers, blanks, CRLF, comment lines,
// lines longer than 64 bytes and a last line without a line break.
TEST(LogReader, LinesParseExactlyLikeFromChars) {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> len(1, 20), kind(0, 9);
  const char* kSpecial[] = {".5",    "1.",        "-.5",       "-0",        "007",
                            "0.000", "-12345678", "123456789", "1.2345678", "12345678.1234567",
                            "1e5",   "2E-3"};
  auto number = [&]() {
    if (rng() % 16 == 0) return std::string(kSpecial[rng() % std::size(kSpecial)]);
    std::string s;
    if (rng() % 2) s += '-';
    const int k = kind(rng);
    const int n = k < 6 ? 1 + static_cast<int>(rng() % 8) : len(rng);
    const int dot = k < 3 ? -1 : static_cast<int>(rng() % (n + 1));
    for (int i = 0; i < n; ++i) {
      if (i == dot) s += '.';
      s += static_cast<char>('0' + rng() % 10);
    }
    if (dot == n) s += '0';
    if (k == 9) s += "e" + std::to_string(static_cast<int>(rng() % 21) - 10);
    return s;
  };
  std::string text = "t,temp_c,ax,ay,az,gx,gy,gz,pose,chamber_c\n";
  std::vector<std::array<std::string, 10>> fields;
  for (int row = 0; row < 20000; ++row) {
    std::array<std::string, 10> f;
    for (int c = 0; c < 10; ++c) f[c] = number();
    f[8] = std::to_string(static_cast<int>(rng() % 30) - 1);  // pose
    const int style = static_cast<int>(rng() % 20);
    std::string line;
    for (int c = 0; c < 10; ++c) {
      if (c > 0) line += ',';
      line += (style == 0 && c == 3) ? " " + f[c] + " " : f[c];
    }
    if (style == 1) line += '\r';
    if (style == 2) text += "# a comment line\n";
    text += line + (row + 1 < 20000 ? "\n" : "");  // the last line has no line break
    fields.push_back(f);
  }
  TempDir dir;
  WriteText(dir.File("mix.csv"), text);
  for (int threads : {1, 2}) {
    LogReaderOptions o;
    o.threads = threads;
    o.block_bytes = 4096 + 17;
    const std::vector<LogRow> rows = ReadAll(dir.File("mix.csv"), o);
    ASSERT_EQ(rows.size(), fields.size());
    for (size_t i = 0; i < rows.size(); ++i) {
      const double got[10] = {rows[i].t,        rows[i].temp_c, rows[i].v[0],
                              rows[i].v[1],     rows[i].v[2],   rows[i].v[3],
                              rows[i].v[4],     rows[i].v[5],   static_cast<double>(rows[i].pose),
                              rows[i].chamber_c};
      for (int c = 0; c < 10; ++c) {
        const std::string& s = fields[i][c];
        double want = 0;
        std::from_chars(s.data(), s.data() + s.size(), want);
        ASSERT_EQ(std::memcmp(&want, &got[c], sizeof(double)), 0)
            << "row " << i << " column " << c << " '" << s << "'";
      }
    }
  }
}

// The per-line fast paths at their edges: lines of every length around the
// 32- and 64-byte mask widths (so lines start anywhere in a mask and blocks
// end anywhere in one), fields of 8 and 9 and of 15 and 16 digits (the
// limits of one and two 8-byte words and of the fast paths) with and
// without a point,
// '-0', CRLF and a last line without a line break. Every value must equal
// from_chars of its text (pose ids: the integer), on one and two threads,
// whatever the block size.
TEST(LogReader, FastPathEdgesParseLikeFromChars) {
  std::mt19937_64 rng(17);
  const char* kTokens[] = {
      "0", "-0", "0.0", "-0.0", "7", "-7", "12345678", "-12345678", "123456789", "1234.5678",
      "-1234.5678", "1234567.8", "1.2345678", "0.00000001", "99999999", "9999999.9", "12.5",
      "-40.00", "0.005", "262", "-143", "1", "22.5", "1234567.12345678",
      // 15 and 16 digits: the last has a mantissa above 2^53, where converting
      // it and then dividing by 10^4 rounds twice and misses the correctly
      // rounded value (the parsers must not take that route).
      "91424536013.7893", "-914245360137.7893", "914245360137.7893",
      // Times at 1024 and 6400 Hz (8 to 10 decimals), 9 to 15 digits on
      // either side of the point, and runs just past 15 digits.
      "0.962890625", "-0.0009765625", "1234.00015625", "0.00015625", "123456789.5",
      "123456789012345", "-12345678901234", "1.00000000000001", "-0.00000000000001",
      "99999999999999.9", "0.123456789012345", "1234567890123456", "12345678901234567",
      "9007199254740993", "0.9007199254740993"};
  const char* kPoses[] = {"-1", "0", "-0", "3", "27", "2.0", "12345678", "2000000000"};
  const int kPoseValue[] = {-1, 0, 0, 3, 27, 2, 12345678, 2000000000};
  std::string text = "t,temp_c,ax,ay,az,gx,gy,gz,pose,chamber_c\n";
  std::vector<std::array<std::string, 10>> fields;
  std::vector<int> poses;
  const int kRows = 6000;
  for (int row = 0; row < kRows; ++row) {
    // Short lines pad a column with leading zeros up to a target length of
    // 10..80 bytes, so every line length (and start offset) occurs.
    const size_t target = 10 + static_cast<size_t>(rng() % 71);
    std::array<std::string, 10> f;
    for (int c = 0; c < 10; ++c) f[c] = kTokens[rng() % std::size(kTokens)];
    if (rng() % 3 == 0) {
      for (int c = 0; c < 10; ++c) f[c] = std::to_string(rng() % 10);
    }
    const size_t pi = rng() % std::size(kPoses);
    f[8] = kPoses[pi];
    size_t len = 9;
    for (const auto& s : f) len += s.size();
    const int pad = static_cast<int>(rng() % 8);  // not the pose column
    if (len < target && f[pad][0] != '-') f[pad].insert(0, target - len, '0');
    const bool crlf = rng() % 7 == 0;
    std::string line;
    for (int c = 0; c < 10; ++c) line += (c > 0 ? "," : "") + f[c];
    text += line + (crlf ? "\r" : "") + (row + 1 < kRows ? "\n" : "");
    fields.push_back(f);
    poses.push_back(kPoseValue[pi]);
  }
  TempDir dir;
  WriteText(dir.File("edges.csv"), text);
  for (int config = 0; config < 6; ++config) {
    LogReaderOptions o;
    o.threads = 1 + config % 2;
    o.block_bytes = 4096 + static_cast<size_t>(config / 2) * 29;
    const std::vector<LogRow> rows = ReadAll(dir.File("edges.csv"), o);
    ASSERT_EQ(rows.size(), fields.size()) << config;
    for (size_t i = 0; i < rows.size(); ++i) {
      const double got[10] = {rows[i].t,        rows[i].temp_c, rows[i].v[0],
                              rows[i].v[1],     rows[i].v[2],   rows[i].v[3],
                              rows[i].v[4],     rows[i].v[5],   0,
                              rows[i].chamber_c};
      for (int c = 0; c < 10; ++c) {
        if (c == 8) continue;
        const std::string& s = fields[i][c];
        double want = 0;
        std::from_chars(s.data(), s.data() + s.size(), want);
        ASSERT_EQ(std::memcmp(&want, &got[c], sizeof(double)), 0)
            << "config " << config << " row " << i << " column " << c << " '" << s << "'";
      }
      ASSERT_EQ(rows[i].pose, poses[i]) << "config " << config << " row " << i;
    }
  }
}

TEST(LogReader, CrlfAndBomReadLikeLf) {
  TempDir dir;
  std::string crlf = "\xEF\xBB\xBF";
  for (const char* c = kSmallLog; *c; ++c) {
    if (*c == '\n') crlf += '\r';
    crlf += *c;
  }
  WriteText(dir.File("lf.csv"), kSmallLog);
  WriteText(dir.File("crlf.csv"), crlf);
  LogReader r(dir.File("crlf.csv"), SingleThread());
  EXPECT_EQ(r.header().metadata.at("format"), "chambercal-log/1");
  EXPECT_EQ(r.header().columns.back(), "pose");
  ExpectSameRows(ReadAll(dir.File("lf.csv")), ReadAll(dir.File("crlf.csv")));
}

TEST(LogReader, GzipIsDetectedByMagicNotName) {
  TempDir dir;
  WriteText(dir.File("plain.csv"), kSmallLog);
  WriteGzip(dir.File("compressed.csv"), kSmallLog);  // no .gz suffix
  WriteText(dir.File("not_really.csv.gz"), kSmallLog);
  LogReader r(dir.File("compressed.csv"), SingleThread());
  EXPECT_TRUE(r.header().gzip);
  const auto plain = ReadAll(dir.File("plain.csv"));
  ExpectSameRows(plain, ReadAll(dir.File("compressed.csv")));
  ExpectSameRows(plain, ReadAll(dir.File("not_really.csv.gz")));
}

TEST(LogReader, MapsColumnsByNameInAnyOrder) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "pose,gz,extra,gy,gx,az,ay,ax,temp_c,t\n"
            "3,6,99,5,4,3,2,1,21.5,0.5\n");
  const auto rows = ReadAll(dir.File("a.csv"), SingleThread());
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].t, 0.5);
  EXPECT_EQ(rows[0].temp_c, 21.5);
  EXPECT_EQ(rows[0].pose, 3);
  for (int k = 0; k < 6; ++k) EXPECT_EQ(rows[0].v[k], k + 1);
}

// Exports that quote their header names ("t","temp_c",...) map like bare
// names; a doubled quote inside is one quote.
TEST(LogReader, QuotedHeaderNamesMapLikeBareOnes) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "\"t\", \"temp_c\",\"ax\",\"ay\",\"az\",\"gx\",\"gy\",\"gz\",\"a \"\"b\"\"\"\n"
            "0.5,21.5,1,2,3,4,5,6,x\n");
  LogReader reader(dir.File("a.csv"), SingleThread());
  ASSERT_EQ(reader.header().columns.size(), 9u);
  EXPECT_EQ(reader.header().columns[1], "temp_c");
  EXPECT_EQ(reader.header().columns[8], "a \"b\"");
  const auto rows = ReadAll(dir.File("a.csv"), SingleThread());
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].t, 0.5);
  EXPECT_EQ(rows[0].temp_c, 21.5);
  for (int k = 0; k < 6; ++k) EXPECT_EQ(rows[0].v[k], k + 1);
}

TEST(LogReader, ForeignLayoutByIndexNameDelimiterAndRate) {
  TempDir dir;
  // Semicolons, renamed columns, time in milliseconds.
  WriteText(dir.File("a.csv"),
            "ms;T;x;y;z;wx;wy;wz\n"
            "1000;30;1;2;3;4;5;6\n"
            "1010;30;1;2;3;4;5;6\n");
  LogReaderOptions o = SingleThread();
  o.mapping.delimiter = ';';
  o.mapping.time_scale = 1e-3;
  const char* names[] = {"ms", "T", "x", "y", "z", "wx", "wy", "wz"};
  for (int f = 0; f < 8; ++f) o.mapping.source[f] = names[f];
  auto rows = ReadAll(dir.File("a.csv"), o);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_DOUBLE_EQ(rows[1].t, 1.01);
  EXPECT_EQ(rows[1].v[5], 6);
  // Headerless whitespace columns by index, no time column: t from the rate.
  WriteText(dir.File("b.txt"), "  1 2 3 4 5 6 7\n\t1 2 3 4 5 6 7  \n1 2 3 4 5 6 7\n");
  LogReaderOptions w = SingleThread();
  w.mapping.delimiter = ' ';
  w.mapping.header = false;
  w.mapping.rate_hz = 4;
  w.mapping.source = {"-", "#7", "#1", "#2", "#3", "#4", "#5", "#6", "-", "-"};
  rows = ReadAll(dir.File("b.txt"), w);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[2].t, 0.5);
  EXPECT_EQ(rows[2].temp_c, 7);
  EXPECT_EQ(rows[2].v[0], 1);
}

// Layouts whose every column is mapped take the all-mapped fast path, which
// writes whole rows: the fields a layout lacks keep their defaults (temp_c
// and chamber_c 0, pose -1), columns in any order land in their fields, and
// a time in milliseconds is scaled.
TEST(LogReader, AllMappedLayoutsKeepDefaultsOfAbsentFields) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "gz,ms,ay,ax,az,gx,gy\n"
            "-6,1000,2,-1,3,4,5.5\n"
            "16,1012,12,11,13,14,-15\n");
  WriteText(dir.File("b.csv"),
            "chamber_c,pose,t,ax,ay,az,gx,gy,gz\n"
            "-40.25,7,0.5,1,2,3,4,5,6\n");
  LogReaderOptions a = SingleThread();
  a.mapping.time_scale = 1e-3;
  a.mapping.source[static_cast<int>(Field::kT)] = "ms";
  a.mapping.source[static_cast<int>(Field::kTempC)] = "-";
  auto rows = ReadAll(dir.File("a.csv"), a);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].t, 1012 * 1e-3);
  const std::array<double, 6> want = {11, 12, 13, 14, -15, 16};
  EXPECT_EQ(rows[1].v, want);
  EXPECT_EQ(rows[0].v[4], 5.5);
  for (const LogRow& r : rows) {
    EXPECT_EQ(r.temp_c, 0);
    EXPECT_EQ(r.chamber_c, 0);
    EXPECT_EQ(r.pose, -1);
  }
  LogReaderOptions b = SingleThread();
  b.mapping.source[static_cast<int>(Field::kTempC)] = "-";
  rows = ReadAll(dir.File("b.csv"), b);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].t, 0.5);
  EXPECT_EQ(rows[0].temp_c, 0);
  EXPECT_EQ(rows[0].chamber_c, -40.25);
  EXPECT_EQ(rows[0].pose, 7);
  EXPECT_EQ(rows[0].v[5], 6);
}

TEST(LogReader, ImuTkLayout) {
  TempDir dir;
  WriteText(dir.File("acc.mat"),
            "   2.9840000e-02   3.3108000e+04   3.3329000e+04   3.6429000e+04\n"
            "   3.9857000e-02   3.3096000e+04   3.3336000e+04   3.6437000e+04\n");
  LogReaderOptions o = SingleThread();
  o.mapping = ColumnMapping::ImuTk(Field::kAx);
  const auto rows = ReadAll(dir.File("acc.mat"), o);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].t, 3.9857e-2);
  EXPECT_EQ(rows[1].v[2], 36437);
  EXPECT_EQ(rows[1].v[3], 0);
}

// Blocks are parsed on worker threads; the rows and their line numbers must
// not depend on the thread count or the block size.
TEST(LogReader, RowsDoNotDependOnThreadsOrBlocks) {
  TempDir dir;
  testing::SweepOptions so;
  so.plateaus_c = {20};
  so.soak_s = 600;  // ~40k rows, ~1.3 MB
  std::string text = testing::MakeSweep(so);
  // Comments and blank lines in the data are skipped but counted as lines.
  text.insert(text.find('\n', text.size() / 3) + 1, "# a comment\n\n");
  WriteText(dir.File("a.csv"), text);
  std::vector<long long> lines1, lines;
  LogReaderOptions o1 = SingleThread();
  const auto ref = ReadAll(dir.File("a.csv"), o1, &lines1);
  EXPECT_EQ(lines1.back(), static_cast<long long>(std::count(text.begin(), text.end(), '\n')));
  for (int threads : {2, 4}) {
    for (size_t block : {size_t{4096}, size_t{65536}, size_t{1} << 20}) {
      LogReaderOptions o;
      o.threads = threads;
      o.block_bytes = block;
      lines.clear();
      ExpectSameRows(ref, ReadAll(dir.File("a.csv"), o, &lines));
      EXPECT_EQ(lines, lines1) << threads << " " << block;
    }
  }
}

// ------------------------------------------------------------ errors
std::string ErrorOf(const std::string& path, LogReaderOptions o = SingleThread()) {
  try {
    ReadAll(path, o);
  } catch (const Error& e) {
    return std::string(e.kind() == ErrorKind::kInput ? "input|" : "other|") + e.what();
  }
  return "no error";
}

void ExpectInputError(const std::string& path, const std::string& where, const std::string& what) {
  for (int threads : {1, 2}) {
    LogReaderOptions o;
    o.threads = threads;
    o.block_bytes = 4096;
    const std::string e = ErrorOf(path, o);
    EXPECT_EQ(e.rfind("input|", 0), 0u) << e;
    EXPECT_NE(e.find(path + ":" + where + ": input error: "), std::string::npos)
        << "want " << where << " in " << e;
    EXPECT_NE(e.find(what), std::string::npos) << "want '" << what << "' in " << e;
  }
}

const char* kHeader = "t,temp_c,ax,ay,az,gx,gy,gz,pose\n";

TEST(LogReaderErrors, MalformedNumber) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            std::string(kHeader) + "0,25,1,2,3,4,5,6,0\n0.01,25,1,2x,3,4,5,6,0\n");
  ExpectInputError(dir.File("a.csv"), "3:11", "column 4 ('ay'): '2x' is not a finite number");
  WriteText(dir.File("b.csv"), std::string(kHeader) + "0,25,1,2,3,NaN,5,6,0\n");
  ExpectInputError(dir.File("b.csv"), "2:12", "column 6 ('gx'): 'NaN' is not a finite number");
  WriteText(dir.File("c.csv"), std::string(kHeader) + "0,25,1,,3,4,5,6,0\n");
  ExpectInputError(dir.File("c.csv"), "2:8", "column 4 ('ay') is empty");
}

TEST(LogReaderErrors, WrongFieldCount) {
  TempDir dir;
  WriteText(dir.File("few.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,0\n0.01,25,1,2,3\n");
  ExpectInputError(dir.File("few.csv"), "3:14", "row has 5 fields, the header has 9");
  WriteText(dir.File("many.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,0,7,8\n");
  ExpectInputError(dir.File("many.csv"), "2:19", "row has 11 fields, the header has 9");
  // An unmapped last column ends at a delimiter too: the extra field is an
  // error on every path (a line without blanks once took it as the note's).
  WriteText(dir.File("note.csv"), std::string("t,temp_c,ax,ay,az,gx,gy,gz,pose,note\n") +
                                      "0,25,1,2,3,4,5,6,0,ok\n0.01,25,1,2,3,4,5,6,0,a,b\n");
  ExpectInputError(dir.File("note.csv"), "3:24", "row has 11 fields, the header has 10");
}

// A tab delimiter is not a blank around a field: lines that leave the fast
// paths (an exponent, a blank, an empty field) read as the others do, and an
// empty field is reported as empty where it is.
TEST(LogReaderErrors, TabIsADelimiterNotABlank) {
  TempDir dir;
  LogReaderOptions o = SingleThread();
  o.mapping.delimiter = '\t';
  WriteText(dir.File("a.tsv"),
            "t\ttemp_c\tax\tay\taz\tgx\tgy\tgz\n0\t25\t1\t2\t3\t4\t5\t6\n"
            "0.01\t25\t1e1\t 2 \t3\t4\t5\t6\n\n");
  const std::vector<LogRow> rows = ReadAll(dir.File("a.tsv"), o);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].t, 0.01);
  EXPECT_EQ(rows[1].v[0], 10);
  EXPECT_EQ(rows[1].v[1], 2);
  WriteText(dir.File("b.tsv"), "t\ttemp_c\tax\tay\taz\tgx\tgy\tgz\n0.01\t25\t\t2\t3\t4\t5\t6\n");
  EXPECT_NE(ErrorOf(dir.File("b.tsv"), o).find("b.tsv:2:9: input error: column 3 ('ax') is empty"),
            std::string::npos)
      << ErrorOf(dir.File("b.tsv"), o);
  // A line of delimiters only is a row of empty fields, not a blank line.
  WriteText(dir.File("c.tsv"), "t\ttemp_c\tax\tay\taz\tgx\tgy\tgz\n\t\t\t\t\t\t\t\n");
  EXPECT_NE(ErrorOf(dir.File("c.tsv"), o).find("c.tsv:2:1: input error: column 1 ('t') is empty"),
            std::string::npos)
      << ErrorOf(dir.File("c.tsv"), o);
}

TEST(LogReaderErrors, MissingRequiredColumn) {
  TempDir dir;
  WriteText(dir.File("a.csv"), "# unit: x\nt,temp_c,ax,ay,gx,gy,gz\n0,1,2,3,4,5,6\n");
  ExpectInputError(dir.File("a.csv"), "2:1", "missing required column 'az'");
  WriteText(dir.File("b.csv"), "t,t,ax,ay,az,gx,gy,gz\n");
  ExpectInputError(dir.File("b.csv"), "1:3", "header names column 't' twice");
}

TEST(LogReaderErrors, EmptyHeaderOnlyAndMetadataOnly) {
  TempDir dir;
  WriteText(dir.File("empty.csv"), "");
  EXPECT_NE(ErrorOf(dir.File("empty.csv"))
                .find("input|" + dir.File("empty.csv") + ": input error: log file is empty"),
            std::string::npos)
      << ErrorOf(dir.File("empty.csv"));
  WriteText(dir.File("header.csv"), "# unit: x\n" + std::string(kHeader) + "\n# end\n");
  ExpectInputError(dir.File("header.csv"), "4", "log has a header but no data rows");
  WriteText(dir.File("meta.csv"), "# unit: x\n# sensor: y\n");
  ExpectInputError(dir.File("meta.csv"), "2", "log has no header row");
}

TEST(LogReaderErrors, BinaryGarbage) {
  TempDir dir;
  std::string junk = std::string(kHeader) + "0,25,1,2,3,4,5,6,0\n0.01,25,1,2,";
  junk += std::string("\x00\x01\x02\xff", 4) + ",4,5,6,0\n";
  WriteText(dir.File("a.csv"), junk);
  ExpectInputError(dir.File("a.csv"), "3:13", "binary data (byte 0x00) in column 5 ('az')");
  // A binary file from the first byte.
  std::string bin(5000, '\0');
  std::mt19937 rng(3);
  for (char& c : bin) c = static_cast<char>(rng() % 256);
  bin[0] = 0x7f;  // not a compression magic
  WriteText(dir.File("b.bin"), bin);
  EXPECT_NE(ErrorOf(dir.File("b.bin")).find("input|"), std::string::npos);
  EXPECT_NE(ErrorOf(dir.File("b.bin")).find("binary data"), std::string::npos)
      << ErrorOf(dir.File("b.bin"));
}

TEST(LogReaderErrors, TenMegabyteLine) {
  TempDir dir;
  const std::string long_line(10u << 20, '1');
  WriteText(dir.File("a.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,0\n" + long_line);
  ExpectInputError(dir.File("a.csv"), "3:1", "line is longer than 1048576 bytes");
  WriteText(dir.File("b.csv"), long_line + "\n");
  ExpectInputError(dir.File("b.csv"), "1:1", "line is longer than 1048576 bytes");
  WriteText(dir.File("c.csv"), std::string(kHeader) + long_line + "\n0,25,1,2,3,4,5,6,0\n");
  ExpectInputError(dir.File("c.csv"), "2:1", "line is longer than 1048576 bytes");
}

// The two gzip decoders (ISA-L where the build has it, and zlib) read the
// same streams alike: one member, concatenated members, bytes after the last
// member that do not start another (ignored, as gzip and zlib do), blocks
// of every size and two threads. A truncated stream, a damaged one and one
// whose CRC is wrong are input errors in both, also when a bad line comes
// before the damage.
TEST(LogReader, GzipDecodersReadTheSameStreams) {
  TempDir dir;
  testing::SweepOptions so;
  so.plateaus_c = {20, 30};
  const std::string text = testing::MakeSweep(so);
  const size_t half = text.find('\n', text.size() / 2) + 1;
  WriteText(dir.File("plain.csv"), text);
  WriteGzip(dir.File("one.csv.gz"), text);
  WriteGzip(dir.File("a.gz"), text.substr(0, half));
  WriteGzip(dir.File("b.gz"), text.substr(half));
  const std::string one = testing::ReadText(dir.File("one.csv.gz"));
  WriteText(dir.File("two.csv.gz"),
            testing::ReadText(dir.File("a.gz")) + testing::ReadText(dir.File("b.gz")));
  WriteText(dir.File("trailing.csv.gz"), one + std::string(5000, '\0') + "junk");
  const std::vector<LogRow> want = ReadAll(dir.File("plain.csv"), SingleThread());
  for (const char* name : {"one.csv.gz", "two.csv.gz", "trailing.csv.gz"}) {
    for (int config = 0; config < 6; ++config) {
      LogReaderOptions o;
      o.use_isal = config % 2 == 0;
      o.threads = config < 4 ? 1 : 2;
      o.block_bytes = config < 2 ? 4096 : config < 4 ? 100003 : 1 << 19;
      SCOPED_TRACE(std::string(name) + " config " + std::to_string(config));
      ExpectSameRows(want, ReadAll(dir.File(name), o));
    }
  }
  std::string bad_crc = one;
  bad_crc[bad_crc.size() - 6] ^= 0x40;  // the CRC-32 of the trailer
  std::string damaged = one;
  for (size_t i = damaged.size() / 2; i < damaged.size() / 2 + 64; ++i) damaged[i] = '\x55';
  WriteText(dir.File("cut.csv.gz"), one.substr(0, one.size() / 2));
  WriteText(dir.File("crc.csv.gz"), bad_crc);
  WriteText(dir.File("damaged.csv.gz"), damaged);
  for (const char* name : {"cut.csv.gz", "crc.csv.gz", "damaged.csv.gz"}) {
    for (bool isal : {true, false}) {
      LogReaderOptions o = SingleThread();
      o.use_isal = isal;
      const std::string e = ErrorOf(dir.File(name), o);
      EXPECT_NE(
          e.find("input|" + dir.File(name) + ": input error: gzip data is damaged or truncated"),
          std::string::npos)
          << name << " isal " << isal << ": " << e;
    }
  }
  // A bad line in an intact stream is that line's error; before damage, the
  // damage is the error, and it names the line (which it may have garbled).
  const size_t bad_at = text.find('\n', 2000) + 1;
  const std::string bad_text =
      text.substr(0, bad_at) + "1.2.3" + text.substr(text.find(',', bad_at));
  WriteGzip(dir.File("bad_line.csv.gz"), bad_text);
  std::string bad_then_cut = testing::ReadText(dir.File("bad_line.csv.gz"));
  bad_then_cut.resize(bad_then_cut.size() - 100);
  WriteText(dir.File("bad_then_cut.csv.gz"), bad_then_cut);
  const long long bad_line = std::count(bad_text.begin(), bad_text.begin() + bad_at, '\n') + 1;
  for (int config = 0; config < 4; ++config) {
    LogReaderOptions o;
    o.use_isal = config % 2 == 0;
    o.threads = config < 2 ? 1 : 2;
    o.block_bytes = 4096;
    const std::string line_error = ErrorOf(dir.File("bad_line.csv.gz"), o);
    EXPECT_NE(line_error.find("bad_line.csv.gz:" + std::to_string(bad_line) +
                              ":1: input error: "
                              "column 1 ('t'): '1.2.3' is not a finite number"),
              std::string::npos)
        << line_error;
    const std::string damage = ErrorOf(dir.File("bad_then_cut.csv.gz"), o);
    EXPECT_NE(damage.find("bad_then_cut.csv.gz: input error: gzip data is damaged or truncated: "),
              std::string::npos)
        << damage;
    EXPECT_NE(damage.find("the text before the damage may be garbled too (line " +
                          std::to_string(bad_line) +
                          ": column 1 ('t'): '1.2.3' is not a finite "
                          "number)"),
              std::string::npos)
        << damage;
  }
}

TEST(LogReaderErrors, DamagedCompression) {
  TempDir dir;
  testing::SweepOptions so;
  so.plateaus_c = {20};
  WriteGzip(dir.File("full.csv.gz"), testing::MakeSweep(so));
  std::string gz = testing::ReadText(dir.File("full.csv.gz"));
  WriteText(dir.File("cut.csv.gz"), gz.substr(0, gz.size() / 2));
  const std::string e = ErrorOf(dir.File("cut.csv.gz"));
  EXPECT_NE(e.find("input|" + dir.File("cut.csv.gz") +
                   ": input error: gzip data is damaged or "
                   "truncated"),
            std::string::npos)
      << e;
  WriteText(dir.File("z.csv.zst"), std::string("\x28\xb5\x2f\xfd", 4) + "rest");
  EXPECT_NE(ErrorOf(dir.File("z.csv.zst")).find("compressed with zstd"), std::string::npos);
}

TEST(LogReaderErrors, PoseMustBeAnInteger) {
  TempDir dir;
  WriteText(dir.File("a.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,2.5\n");
  ExpectInputError(dir.File("a.csv"), "2:18", "pose id must be an integer >= -1");
  WriteText(dir.File("b.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,-2\n");
  ExpectInputError(dir.File("b.csv"), "2:18", "pose id must be an integer >= -1");
}

TEST(LogReaderErrors, RowsBeforeTheErrorComeFirst) {
  TempDir dir;
  WriteText(dir.File("a.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,0\n1,25,1,2,3,4,5,6,zz\n");
  LogReader reader(dir.File("a.csv"), SingleThread());
  const RowBatch* b = reader.Next();
  ASSERT_NE(b, nullptr);
  EXPECT_EQ(b->rows.size(), 1u);
  EXPECT_THROW(reader.Next(), Error);
}

TEST(LogReaderErrors, MissingFileAndFolderAreIoErrors) {
  TempDir dir;
  const std::string e = ExpectError([&] { LogReader r(dir.File("nope.csv"), {}); }, ErrorKind::kIo,
                                    {dir.File("nope.csv"), "cannot open log"});
  EXPECT_EQ(e.find("WRONG"), std::string::npos) << e;
  const std::string f =
      ExpectError([&] { LogReader r(dir.path(), {}); }, ErrorKind::kIo, {"is a folder"});
  EXPECT_EQ(f.find("WRONG"), std::string::npos) << f;
  EXPECT_EQ(f.find("MISSING"), std::string::npos) << f;
}

// The tests that run on each parse path (parse_block.h): the portable one
// (LogReaderOptions::portable_parser) and the default, the widest this build
// and CPU have. Where that is the portable one too, the second run is
// skipped and says that the wide path was not tested.
class LogReaderOnParsePath : public ::testing::TestWithParam<bool> {
 protected:
  void SetUp() override {
    if (GetParam()) return;
    const ParsePath widest = WidestParsePath();
    std::cout << "default parse path: " << ParsePathName(widest) << "\n";
    if (widest == ParsePath::kPortable) {
      GTEST_SKIP() << "no wider parse path than the portable one on this CPU or build: the "
                      "wide path is NOT tested here";
    }
  }
  // `o` on this test's parse path.
  static LogReaderOptions On(LogReaderOptions o) {
    o.portable_parser = GetParam();
    return o;
  }
};

INSTANTIATE_TEST_SUITE_P(ParsePaths, LogReaderOnParsePath, ::testing::Values(true, false),
                         [](const ::testing::TestParamInfo<bool>& info) {
                           return std::string(info.param ? "Portable" : "Default");
                         });

// A bad line is reported at its line and the bad field's column, on one
// and two threads, wherever it sits in the 64-byte masks of the fast paths.
TEST_P(LogReaderOnParsePath, BadFieldReportedWhereverItSitsInTheMasks) {
  const char* kBad[] = {"1.2.3", "--1",  "1-2", "",  "1e",         "2x",  "- 1",
                        "+-1",   "1..2", ".",   "-", "123456789x", "\x01"};
  const char* kBadPose[] = {"2.5", "-2", "2000000001", "-1.5", "1e400"};
  TempDir dir;
  int n = 0;
  for (int lead = 0; lead < 70; lead += 3) {
    for (int which = 0; which < 3; ++which) {
      // `lead` digits in the first field move the bad field through the masks.
      std::string line = "1" + std::string(static_cast<size_t>(lead), '0') + ",25.5,1,2,3,4,5,6,";
      if (which == 0) {
        line += "0," + std::string(kBad[n % std::size(kBad)]);
      } else if (which == 1) {
        line += std::string(kBadPose[n % std::size(kBadPose)]) + ",20";
      } else {
        line += n % 2 ? "0,20,7" : "0";  // too many or too few fields
      }
      // The column named: the bad field's first byte; for a field too few,
      // the end of the line; for one too many, the delimiter before it.
      size_t column = 0;
      if (which < 2) {
        const int field = which == 0 ? 9 : 8;  // 0-based: chamber_c, pose
        size_t at = 0;
        for (int k = 0; k < field; ++k) at = line.find(',', at) + 1;
        column = at + 1;
      } else {
        column = n % 2 ? line.rfind(',') + 1 : line.size() + 1;
      }
      const std::string path = dir.File("bad" + std::to_string(n++) + ".csv");
      WriteText(path, "t,temp_c,ax,ay,az,gx,gy,gz,pose,chamber_c\n0,25,1,2,3,4,5,6,0,20\n" + line +
                          "\n0,25,1,2,3,4,5,6,0,20\n");
      LogReaderOptions two;
      two.threads = 2;
      two.block_bytes = 4096;
      const std::string e = ErrorOf(path, On(SingleThread()));
      EXPECT_EQ(e.rfind("input|", 0), 0u) << line << ": " << e;
      EXPECT_NE(e.find(path + ":3:" + std::to_string(column) + ": input error: "),
                std::string::npos)
          << line << ": " << e;
      EXPECT_EQ(e, ErrorOf(path, On(two))) << line;
    }
  }
}

// What one read of a file gave: its rows with their absolute lines, and the
// error that ended it ("" for none).
struct ReadOutcome {
  std::vector<LogRow> rows;
  std::vector<long long> lines;
  std::string error;
};

ReadOutcome ReadOutcomeOf(const std::string& path, const LogReaderOptions& o) {
  ReadOutcome out;
  try {
    ReadInto(path, o, &out.rows, &out.lines);
  } catch (const Error& e) {
    out.error = std::string(e.kind() == ErrorKind::kInput ? "input|" : "other|") + e.what();
  }
  return out;
}

// The same error, lines and rows (their first `row_bytes` bytes) in two
// reads of `text`.
void ExpectSameOutcome(const ReadOutcome& got, const ReadOutcome& want, size_t row_bytes,
                       const std::string& text) {
  ASSERT_EQ(got.error, want.error) << text;
  ASSERT_EQ(got.lines, want.lines) << text;
  ASSERT_EQ(got.rows.size(), want.rows.size()) << text;
  for (size_t i = 0; i < got.rows.size(); ++i) {
    ASSERT_EQ(std::memcmp(&got.rows[i], &want.rows[i], row_bytes), 0) << "row " << i << " of\n"
                                                                      << text;
  }
}

// A column layout of the mutation test.
struct Layout {
  char delim;
  std::vector<std::string> names;
};

// The layouts of the mutation tests: all columns mapped, unmapped ones at
// the end and in the middle, a layout without pose and chamber columns, and
// tab and semicolon delimiters (a tab delimiter is not a blank).
const Layout kMutationLayouts[] = {
    {',', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose", "chamber_c"}},
    {',', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose", "chamber_c", "note"}},
    {',', {"t", "note", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose"}},
    {',', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz"}},
    {'\t', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose", "chamber_c"}},
    {'\t', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose", "note"}},
    {';', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose", "chamber_c"}},
    {' ', {"t", "temp_c", "ax", "ay", "az", "gx", "gy", "gz", "pose"}}};

// A log of `layout`: its header and 4..13 valid lines, then 1..3 random
// edits (stray signs, points, delimiters, blanks, CRs, exponents, letters,
// NULs, long digit runs, lines cut short or joined).
std::string MutatedLog(std::mt19937_64& rng, const Layout& layout) {
  const char* kValid[] = {"0",      "-0",     "12",     "-143",  "262",        "7.25",
                          "-40.00", "22.5",   "0.0005", "1e-3",  "1234.56789", "0.962890625",
                          "16384",  "-16384", "3",      "99.99", "100.000001", "-0.5"};
  const std::string kAlphabet = std::string("0123456789.-+,;eE \t\r#x\xff\n", 25) + '\0';
  const char delim = layout.delim;
  std::string header;
  for (const std::string& n : layout.names) {
    header += (header.empty() ? "" : std::string(1, delim)) + n;
  }
  std::vector<std::string> lines;
  const int nlines = 4 + static_cast<int>(rng() % 10);
  for (int i = 0; i < nlines; ++i) {
    std::string line;
    for (const std::string& name : layout.names) {
      if (!line.empty()) line += delim;
      line += name == "pose" ? std::to_string(static_cast<int>(rng() % 30) - 1)
                             : std::string(kValid[rng() % std::size(kValid)]);
    }
    lines.push_back(line);
  }
  const int edits = 1 + static_cast<int>(rng() % 3);
  for (int e = 0; e < edits; ++e) {
    std::string& line = lines[rng() % lines.size()];
    const size_t at = rng() % (line.size() + 1);
    const char c = kAlphabet[rng() % kAlphabet.size()];
    switch (rng() % 7) {
      case 0:
        if (at < line.size()) line[at] = c;
        break;
      case 1:
        line.insert(at, 1, c);
        break;
      case 2:
        if (at < line.size()) line.erase(at, 1);
        break;
      case 3:  // a long run of digits: 13 to 22
        line.insert(at, std::string(13 + rng() % 10, static_cast<char>('1' + rng() % 9)));
        break;
      case 4:
        line.resize(at);
        break;
      case 5:  // a field too many or too few
        line.insert(at, 1, delim);
        break;
      default:
        line.insert(at, "e" + std::to_string(static_cast<int>(rng() % 40) - 20));
        break;
    }
  }
  std::string text = header + "\n";
  for (const std::string& l : lines) text += l + "\n";
  if (rng() % 4 == 0) text.pop_back();  // no line break at the end
  return text;
}

// The lines of a text (an edit may have added line breaks).
std::vector<std::string> LinesOf(const std::string& text) {
  std::vector<std::string> out;
  for (size_t b = 0; b <= text.size();) {
    size_t nl = text.find('\n', b);
    if (nl == std::string::npos) nl = text.size();
    out.push_back(text.substr(b, nl - b));
    b = nl + 1;
  }
  return out;
}

// Blanks around a field are allowed, except a tab that is the delimiter
// (' ': columns separated by runs of blanks).
std::string_view TrimField(std::string_view f, char delim) {
  const auto blank = [delim](char c) {
    return (c == ' ' || c == '\t') && (c != delim || delim == ' ');
  };
  while (!f.empty() && blank(f.front())) f.remove_prefix(1);
  while (!f.empty() && blank(f.back())) f.remove_suffix(1);
  return f;
}

// A data row the oracle expects: its line and per column its value (0 for
// the note).
struct ExpectedRow {
  long long line;
  std::vector<double> values;
};

// The oracle's verdict on a line: a row, bad the way a cut leaves a line
// (too few fields, or a field that is not a number), or bad otherwise (too
// many fields, NaN/Inf/out of range, a bad pose id, binary data). As the
// reader, it names the first problem from the left.
enum class Verdict { kRow, kCut, kBad };

// The verdict on a mapped field `raw` that is not a finite number.
Verdict FieldVerdict(std::string_view raw, std::string_view s) {
  for (char ch : raw) {
    const auto u = static_cast<unsigned char>(ch);
    if ((u < 0x20 && u != '\t' && u != '\r') || u == 0x7f) return Verdict::kBad;
  }
  if (!s.empty() && (s[0] == '+' || s[0] == '-')) s.remove_prefix(1);
  std::string lower(s.substr(0, 3));
  for (char& ch : lower) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (lower == "nan" || lower == "inf") return Verdict::kBad;
  double v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec == std::errc::result_out_of_range && end == s.data() + s.size()) return Verdict::kBad;
  return Verdict::kCut;
}

// The oracle's reading of one line (no line break): its values, or the
// verdict that the reader must reject it.
Verdict OracleLine(std::string_view l, const Layout& layout, std::vector<double>* values) {
  const char delim = layout.delim;
  std::vector<std::string_view> f;
  if (delim == ' ') {
    const std::string_view trimmed = TrimField(l, delim);
    for (size_t b = 0; b < trimmed.size();) {
      size_t d = trimmed.find_first_of(" \t", b);
      if (d == std::string_view::npos) d = trimmed.size();
      f.push_back(trimmed.substr(b, d - b));
      b = trimmed.find_first_not_of(" \t", d);
    }
  } else {
    for (size_t b = 0;;) {
      const size_t d = l.find(delim, b);
      f.push_back(l.substr(b, d == std::string_view::npos ? std::string_view::npos : d - b));
      if (d == std::string_view::npos) break;
      b = d + 1;
    }
  }
  for (size_t c = 0; c < layout.names.size(); ++c) {
    if (c >= f.size()) return Verdict::kCut;  // too few fields
    const std::string& name = layout.names[c];
    if (name == "note") {
      values->push_back(0);
      continue;
    }
    std::string_view s = TrimField(f[c], delim);
    if (s.empty()) return Verdict::kCut;
    const std::string_view signed_s = s;  // the field with its '+'
    if (!s.empty() && s.front() == '+') {
      s.remove_prefix(1);
      if (!s.empty() && (s.front() == '-' || s.front() == '+')) {
        return FieldVerdict(f[c], signed_s);
      }
    }
    double v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (s.empty() || ec != std::errc() || end != s.data() + s.size() || !std::isfinite(v)) {
      return FieldVerdict(f[c], signed_s);
    }
    if (name == "pose") {
      if (!(v >= -1 && v <= 2e9 && v == std::floor(v))) return Verdict::kBad;
      v = static_cast<double>(static_cast<int32_t>(v));
    }
    values->push_back(v);
  }
  return f.size() > layout.names.size() ? Verdict::kBad : Verdict::kRow;
}

// The oracle: each line after the header is blank, a comment, a row (its
// fields split at the delimiter, blanks around them trimmed, each mapped
// one a finite number for from_chars, the pose an integer in -1..2e9) or
// bad. The reader must return the rows up to the first bad line (*first_bad,
// 1-based; 0 for none) and then report that line; a last line without a line
// break that is bad the way a cut leaves it is dropped instead.
std::vector<ExpectedRow> OracleRows(const std::vector<std::string>& file_lines,
                                    const Layout& layout, long long* first_bad) {
  std::vector<ExpectedRow> want;
  *first_bad = 0;
  for (size_t n = 1; n < file_lines.size(); ++n) {
    std::string_view l = file_lines[n];
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    const std::string_view trimmed = TrimField(l, layout.delim);
    if (trimmed.empty() || trimmed.front() == '#') continue;  // blank lines and comments
    ExpectedRow e{static_cast<long long>(n) + 1, {}};
    const Verdict verdict = OracleLine(l, layout, &e.values);
    // (The last of LinesOf is "" after a final line break.)
    if (verdict == Verdict::kCut && n + 1 == file_lines.size()) break;
    if (verdict != Verdict::kRow) {
      *first_bad = static_cast<long long>(n) + 1;
      break;
    }
    want.push_back(std::move(e));
  }
  return want;
}

// The value of the column named `name` in a row.
double RowValue(const LogRow& r, const std::string& name) {
  const char* kSensor[] = {"ax", "ay", "az", "gx", "gy", "gz"};
  for (int k = 0; k < 6; ++k) {
    if (name == kSensor[k]) return r.v[static_cast<size_t>(k)];
  }
  return name == "t"           ? r.t
         : name == "temp_c"    ? r.temp_c
         : name == "chamber_c" ? r.chamber_c
         : name == "pose"      ? static_cast<double>(r.pose)
                               : 0;
}

// Mutated logs (MutatedLog) in layouts with all columns mapped or not, with
// and without pose and chamber columns, and with comma, tab, semicolon and
// whitespace delimiters, read on one thread and on two with small blocks:
//   - both reads give the same rows and the same error;
//   - the rows are exactly the data lines before the line the error names
//     (all of them when there is none): nothing is skipped silently;
//   - every value of a row equals from_chars of its field's text (the
//     oracle, OracleRows).
TEST_P(LogReaderOnParsePath, MutatedLinesReadLikeFromChars) {
  std::mt19937_64 rng(23);
  const auto& kLayouts = kMutationLayouts;
  TempDir dir;
  int with_error = 0, rows_checked = 0, cut_dropped = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    const Layout& layout = kLayouts[trial % std::size(kLayouts)];
    const std::vector<std::string>& names = layout.names;
    const std::string text = MutatedLog(rng, layout);
    const std::vector<std::string> file_lines = LinesOf(text);
    const std::string path = dir.File("m" + std::to_string(trial) + ".csv");
    WriteText(path, text);

    LogReaderOptions one = On(SingleThread()), two = On({});
    for (LogReaderOptions* o : {&one, &two}) o->mapping.delimiter = layout.delim;
    two.threads = 2;
    two.block_bytes = 4096;
    const ReadOutcome ref = ReadOutcomeOf(path, one);
    const ReadOutcome got = ReadOutcomeOf(path, two);
    // Without line_in_block and offset, which depend on the blocks.
    ASSERT_NO_FATAL_FAILURE(ExpectSameOutcome(got, ref, offsetof(LogRow, line_in_block), text));

    long long first_bad = 0;
    const std::vector<ExpectedRow> want = OracleRows(file_lines, layout, &first_bad);
    long long error_line = 0;
    if (!ref.error.empty()) {
      ++with_error;
      const std::string at = path + ":";
      const size_t p = ref.error.find(at);
      ASSERT_NE(p, std::string::npos) << ref.error;
      error_line = std::atoll(ref.error.c_str() + p + at.size());
    }
    ASSERT_EQ(error_line, first_bad) << ref.error << "\n" << text;
    ASSERT_EQ(ref.rows.size(), want.size()) << ref.error << "\n" << text;
    // A last line without a line break that is neither a row nor blank: cut.
    const std::string_view last = TrimField(file_lines.back(), layout.delim);
    cut_dropped += first_bad == 0 && !last.empty() && last != "\r" && last.front() != '#' &&
                   (want.empty() || want.back().line != static_cast<long long>(file_lines.size()));
    const bool has_pose = std::find(names.begin(), names.end(), "pose") != names.end();
    const bool has_chamber = std::find(names.begin(), names.end(), "chamber_c") != names.end();
    for (size_t i = 0; i < want.size(); ++i) {
      ASSERT_EQ(ref.lines[i], want[i].line) << text;
      const LogRow& r = ref.rows[i];
      if (!has_pose) {
        ASSERT_EQ(r.pose, -1);
      }
      if (!has_chamber) {
        ASSERT_EQ(r.chamber_c, 0);
      }
      for (size_t c = 0; c < names.size(); ++c) {
        if (names[c] == "note") continue;
        const double value = RowValue(r, names[c]);
        ASSERT_EQ(std::memcmp(&want[i].values[c], &value, sizeof(double)), 0)
            << "column " << c << " of line " << want[i].line << ": "
            << file_lines[static_cast<size_t>(want[i].line - 1)];
      }
      ++rows_checked;
    }
  }
  // Both outcomes occur often enough to mean something.
  EXPECT_GT(with_error, 300);
  EXPECT_GT(rows_checked, 3000);
  EXPECT_GT(cut_dropped, 30);
  std::cout << with_error << " logs with an error, " << cut_dropped << " with a cut last line\n";
}

// A log of `layout` whose lines are plain numbers ([-]digits[.digits])
// of 1 to 26 digits, and pose ids around their limits: lines that the
// all-fields conversion of the wide path takes and lines it declines.
std::string PlainNumbersLog(std::mt19937_64& rng, const Layout& layout) {
  const char* kPose[] = {"-1", "0",  "7",   "29", "-0", "2000000000",
                         "2000000001", "-2", "3.0", "2.5"};
  const auto digits = [&rng](int n) {
    std::string d;
    for (int i = 0; i < n; ++i) d += static_cast<char>('0' + rng() % 10);
    return d;
  };
  std::string text;
  for (const std::string& n : layout.names) {
    text += (text.empty() ? "" : std::string(1, layout.delim)) + n;
  }
  text += "\n";
  const int nlines = 4 + static_cast<int>(rng() % 20);
  for (int i = 0; i < nlines; ++i) {
    std::string line;
    for (const std::string& name : layout.names) {
      if (!line.empty()) line += layout.delim;
      if (name == "pose") {
        line += kPose[rng() % std::size(kPose)];
        continue;
      }
      const bool longer = rng() % 4 == 0;  // up to 26 digits, else up to 6
      if (rng() % 3 == 0) line += '-';
      line += digits(1 + static_cast<int>(rng() % (longer ? 12 : 4)));
      const int f = static_cast<int>(rng() % (longer ? 15 : 4));
      if (f > 0) line += "." + digits(f);
    }
    text += line + (rng() % 8 == 0 ? "\r\n" : "\n");
  }
  return text;
}

// The default parse path (the widest) gives bit for bit the rows and the
// errors of the portable one, on plain logs (PlainNumbersLog) and mutated
// ones (MutatedLog), on one thread and on two with small blocks, with and
// without a time scale.
TEST(LogReader, WideParsePathReadsLikeThePortableOne) {
  const ParsePath widest = WidestParsePath();
  std::cout << "default parse path: " << ParsePathName(widest) << "\n";
  if (widest == ParsePath::kPortable) {
    GTEST_SKIP() << "no wider parse path than the portable one on this CPU or build: the wide "
                    "path is NOT tested here";
  }
  std::mt19937_64 rng(29);
  TempDir dir;
  int rows_compared = 0, errors_compared = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    // Every layout with either kind of log.
    const Layout& layout = kMutationLayouts[(trial / 2) % std::size(kMutationLayouts)];
    const std::string text = trial % 2 ? PlainNumbersLog(rng, layout) : MutatedLog(rng, layout);
    const std::string path = dir.File("w" + std::to_string(trial) + ".csv");
    WriteText(path, text);
    LogReaderOptions o = trial % 4 < 2 ? SingleThread() : LogReaderOptions{};
    if (trial % 4 >= 2) {
      o.threads = 2;
      o.block_bytes = 4096;
    }
    o.mapping.delimiter = layout.delim;
    if (trial % 3 == 0) o.mapping.time_scale = 0.001;
    LogReaderOptions portable = o;
    portable.portable_parser = true;
    const ReadOutcome want = ReadOutcomeOf(path, portable);
    const ReadOutcome got = ReadOutcomeOf(path, o);
    // All members (the padding after them excluded).
    ASSERT_NO_FATAL_FAILURE(ExpectSameOutcome(got, want, offsetof(LogRow, offset) + 4, text));
    rows_compared += static_cast<int>(got.rows.size());
    errors_compared += !want.error.empty();
  }
  // Both outcomes occur often enough to mean something.
  EXPECT_GT(rows_compared, 10000);
  EXPECT_GT(errors_compared, 500);
}

// ------------------------------------------------------------ bad lines
// A log of `n` plain rows (t = i / 100), as text lines without line breaks.
std::vector<std::string> PlainLines(int n) {
  std::vector<std::string> lines;
  for (int i = 0; i < n; ++i) {
    lines.push_back(std::to_string(i) + ".5," + std::to_string(20 + i % 7) + ".25," +
                    std::to_string(i % 13) + ",-" + std::to_string(i % 5) + ",16384,3,-4," +
                    std::to_string(i % 11) + "," + std::to_string(i / 300));
  }
  return lines;
}

std::string Join(const std::vector<std::string>& lines, bool final_break = true) {
  std::string text = kHeader;
  for (size_t i = 0; i < lines.size(); ++i) {
    text += lines[i];
    if (i + 1 < lines.size() || final_break) text += "\n";
  }
  return text;
}

struct Skipped {
  long long line;
  int column;
  BadLineReason reason;
};

// Rows and skipped lines of a whole read (which must not throw).
std::vector<LogRow> ReadSkipping(const std::string& path, const LogReaderOptions& o,
                                 std::vector<Skipped>* skipped) {
  std::vector<LogRow> rows;
  LogReader reader(path, o);
  while (const RowBatch* b = reader.Next()) {
    size_t k = 0;
    for (size_t i = 0; i <= b->rows.size(); ++i) {
      // A skipped line comes after the rows before it and before this one.
      for (; k < b->skipped.size() && b->skipped[k].rows_before == i; ++k) {
        const SkippedLine& s = b->skipped[k];
        skipped->push_back({b->first_line + s.line_in_block, s.column, s.reason});
        EXPECT_FALSE(s.message.empty());
        if (i > 0) {
          EXPECT_LT(b->rows[i - 1].line_in_block, s.line_in_block);
        }
        if (i < b->rows.size()) {
          EXPECT_GT(b->rows[i].line_in_block, s.line_in_block);
        }
      }
      if (i < b->rows.size()) rows.push_back(b->rows[i]);
    }
    EXPECT_EQ(k, b->skipped.size());
  }
  return rows;
}

// The reader options of the bad-line tests: 1 and 2 threads, blocks of
// 4096 bytes (a few hundred lines each), one parse path.
std::vector<LogReaderOptions> BadLineReads(bool portable, BadLines mode) {
  std::vector<LogReaderOptions> all;
  for (int threads : {1, 2}) {
    LogReaderOptions o;
    o.threads = threads;
    o.block_bytes = 4096;
    o.portable_parser = portable;
    o.bad_lines = mode;
    all.push_back(o);
  }
  return all;
}

// Garbled lines in the middle of a log (one of each reason, some of them at
// the start or end of a block): fail stops at the first with its line and
// column; skip reads the rows of the log without them, bit for bit, and
// lists each with its line, column and reason, plain and gzip.
TEST_P(LogReaderOnParsePath, SkipLeavesOutBadLinesAndListsThem) {
  const std::vector<std::string> good = PlainLines(1500);
  struct Bad {
    size_t before;  // index in `good` of the row it precedes
    std::string text;
    int column;
    BadLineReason reason;
  };
  const std::vector<Bad> bad = {
      {100, "100.7,25.0,1,2", 15, BadLineReason::kTooFewFields},
      {101, "100.8,25.0,1,2,3,4,5,6,0,9", 25, BadLineReason::kTooManyFields},
      {400, "400.1,25.0,1,2x,3,4,5,6,0", 14, BadLineReason::kNotANumber},
      {401, "400.2,25.0,1,,3,4,5,6,0", 14, BadLineReason::kNotANumber},
      {700, "700.1,25.0,1,2,3,inf,5,6,0", 18, BadLineReason::kNonFinite},
      {701, "700.2,25.0,1,2,3,4,5,1e999,0", 22, BadLineReason::kNonFinite},
      {900, "900.1,25.0,1,2,3,4,5,6,2.5", 24, BadLineReason::kBadPoseId},
      {1200, std::string("1200.1,25.0,1,2,\x01\x02,4,5,6,0"), 17, BadLineReason::kBinary},
      {1499, "1499.1,25.0,1,2,3,4,5,6", 24, BadLineReason::kTooFewFields},
  };
  std::vector<std::string> lines;
  std::vector<Skipped> want_skipped;
  size_t b = 0;
  for (size_t i = 0; i < good.size(); ++i) {
    for (; b < bad.size() && bad[b].before == i; ++b) {
      lines.push_back(bad[b].text);
      // Line numbers: the header is line 1.
      want_skipped.push_back(
          {static_cast<long long>(lines.size()) + 1, bad[b].column, bad[b].reason});
    }
    lines.push_back(good[i]);
  }
  TempDir dir;
  WriteText(dir.File("clean.csv"), Join(good));
  for (const bool gzip : {false, true}) {
    const std::string path = dir.File(gzip ? "bad.csv.gz" : "bad.csv");
    if (gzip) {
      WriteGzip(path, Join(lines));
    } else {
      WriteText(path, Join(lines));
    }
    const std::vector<LogRow> want = ReadAll(dir.File("clean.csv"), On(SingleThread()));
    for (const LogReaderOptions& o : BadLineReads(GetParam(), BadLines::kFail)) {
      const std::string e = ErrorOf(path, o);
      EXPECT_NE(e.find(path + ":102:15: input error: row has 4 fields, the header has 9"),
                std::string::npos)
          << e;
    }
    for (const LogReaderOptions& o : BadLineReads(GetParam(), BadLines::kSkip)) {
      std::vector<Skipped> skipped;
      const std::vector<LogRow> rows = ReadSkipping(path, o, &skipped);
      ASSERT_NO_FATAL_FAILURE(ExpectSameRows(rows, want));
      ASSERT_EQ(skipped.size(), want_skipped.size());
      for (size_t i = 0; i < skipped.size(); ++i) {
        EXPECT_EQ(skipped[i].line, want_skipped[i].line) << i;
        EXPECT_EQ(skipped[i].column, want_skipped[i].column) << i;
        EXPECT_EQ(skipped[i].reason, want_skipped[i].reason) << i;
      }
    }
  }
}

// A last line cut short by the end of the file (no line break) is dropped
// and listed as cut short in both modes, plain and gzip; a complete last
// line without a line break is data, and one with too many fields is an
// error (no cut gives it).
TEST_P(LogReaderOnParsePath, CutLastLineIsDroppedInBothModes) {
  const std::vector<std::string> good = PlainLines(600);
  TempDir dir;
  WriteText(dir.File("clean.csv"), Join(good));
  const std::vector<LogRow> want = ReadAll(dir.File("clean.csv"), On(SingleThread()));
  const std::string last = "600.5,21.25,2,-0,16384,3,-4,6,2";
  for (const std::string& cut :
       {last.substr(0, 1), last.substr(0, 11), last.substr(0, 12), last.substr(0, 14),
        last.substr(0, last.size() - 1) + "-", std::string("600.5,21.25,2,-0,16384,3,-4,6e")}) {
    std::vector<std::string> lines = good;
    lines.push_back(cut);
    for (const bool gzip : {false, true}) {
      const std::string path = dir.File(gzip ? "cut.csv.gz" : "cut.csv");
      if (gzip) {
        WriteGzip(path, Join(lines, false));
      } else {
        WriteText(path, Join(lines, false));
      }
      for (const BadLines mode : {BadLines::kFail, BadLines::kSkip}) {
        for (const LogReaderOptions& o : BadLineReads(GetParam(), mode)) {
          std::vector<Skipped> skipped;
          const std::vector<LogRow> rows = ReadSkipping(path, o, &skipped);
          ASSERT_NO_FATAL_FAILURE(ExpectSameRows(rows, want)) << cut;
          ASSERT_EQ(skipped.size(), 1u) << cut;
          EXPECT_EQ(skipped[0].line, 602);
          EXPECT_EQ(skipped[0].reason, BadLineReason::kCutShort);
        }
      }
    }
  }
  // Complete without a line break: a row. With a field too many: an error.
  std::vector<std::string> lines = good;
  lines.push_back(last);
  WriteText(dir.File("whole.csv"), Join(lines, false));
  WriteText(dir.File("whole_nl.csv"), Join(lines));
  for (const LogReaderOptions& o : BadLineReads(GetParam(), BadLines::kFail)) {
    std::vector<Skipped> skipped;
    ExpectSameRows(ReadSkipping(dir.File("whole.csv"), o, &skipped),
                   ReadAll(dir.File("whole_nl.csv"), On(SingleThread())));
    EXPECT_TRUE(skipped.empty());
  }
  lines.back() += ",7";
  WriteText(dir.File("many.csv"), Join(lines, false));
  for (const LogReaderOptions& o : BadLineReads(GetParam(), BadLines::kFail)) {
    const std::string e = ErrorOf(dir.File("many.csv"), o);
    EXPECT_NE(e.find(":602:32: input error: row has 10 fields"), std::string::npos) << e;
  }
}

// Without a time column a skipped line is a sample: the rows after it keep
// the times they have in the log (t = line index / rate).
TEST(LogReader, SkippedLineKeepsTheTimesOfARateLog) {
  TempDir dir;
  WriteText(dir.File("a.csv"),
            "temp_c,ax,ay,az,gx,gy,gz\n25,1,2,3,4,5,6\n25,1,2\n25,1,2,3,4,5,6\n25,1,2,3,4,5,6\n");
  LogReaderOptions o = SingleThread();
  o.mapping.source[static_cast<int>(Field::kT)] = "-";
  o.mapping.rate_hz = 10;
  o.bad_lines = BadLines::kSkip;
  const std::vector<LogRow> rows = ReadAll(dir.File("a.csv"), o);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].t, 0.0);
  EXPECT_EQ(rows[1].t, 2 / 10.0);
  EXPECT_EQ(rows[2].t, 3 / 10.0);
}

// A line longer than max_line_bytes is an error in skip mode too.
TEST(LogReaderErrors, LongLineIsNotSkipped) {
  TempDir dir;
  WriteText(dir.File("a.csv"), std::string(kHeader) + "0,25,1,2,3,4,5,6,0\n" +
                                   std::string(5000, '1') + "\n0.1,25,1,2,3,4,5,6,0\n");
  LogReaderOptions o = SingleThread();
  o.max_line_bytes = 4096;
  o.bad_lines = BadLines::kSkip;
  EXPECT_NE(ErrorOf(dir.File("a.csv"), o).find(":3:1: input error: line is longer than 4096"),
            std::string::npos);
}

}  // namespace
}  // namespace chambercal::ingest
