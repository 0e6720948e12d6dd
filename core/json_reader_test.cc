#include "core/json_reader.h"

#include <gtest/gtest.h>

#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "core/json_test_util.h"

namespace chambercal {
namespace {

using Json = nlohmann::ordered_json;

// Same tree, value types included (nlohmann's == takes 1 and 1u and 1.0 as
// equal), doubles bit for bit, members in the same order.
::testing::AssertionResult SameDocument(const Json& a, const Json& b, const std::string& at = "") {
  if (a.type() != b.type()) {
    return ::testing::AssertionFailure() << "at '" << at << "': " << a.type_name() << " "
                                         << a.dump() << " vs " << b.type_name() << " " << b.dump();
  }
  if (a.is_number_float()) {
    const double x = a.get<double>(), y = b.get<double>();
    if (std::memcmp(&x, &y, sizeof x) != 0) {
      return ::testing::AssertionFailure() << "at '" << at << "': " << x << " vs " << y;
    }
  } else if (a.is_array()) {
    if (a.size() != b.size()) return ::testing::AssertionFailure() << "at '" << at << "': sizes";
    for (size_t i = 0; i < a.size(); ++i) {
      auto r = SameDocument(a[i], b[i], at + "/" + std::to_string(i));
      if (!r) return r;
    }
  } else if (a.is_object()) {
    if (a.size() != b.size()) return ::testing::AssertionFailure() << "at '" << at << "': sizes";
    auto ia = a.begin();
    auto ib = b.begin();
    for (; ia != a.end(); ++ia, ++ib) {
      if (ia.key() != ib.key()) {
        return ::testing::AssertionFailure()
               << "at '" << at << "': key " << ia.key() << " vs " << ib.key();
      }
      auto r = SameDocument(ia.value(), ib.value(), at + "/" + ia.key());
      if (!r) return r;
    }
  } else if (a != b) {
    return ::testing::AssertionFailure() << "at '" << at << "': " << a.dump() << " vs " << b.dump();
  }
  return ::testing::AssertionSuccess();
}

// ReadJson accepts exactly what nlohmann accepts, and builds the same tree.
void ExpectLikeNlohmann(const std::string& text) {
  SCOPED_TRACE("text: " + text.substr(0, 200));
  bool nlohmann_ok = true;
  Json expected;
  try {
    expected = Json::parse(text);
  } catch (const Json::exception&) {
    nlohmann_ok = false;
  }
  if (nlohmann_ok) {
    Json got;
    ASSERT_NO_THROW(got = ReadJson(text));
    EXPECT_TRUE(SameDocument(got, expected));
  } else {
    EXPECT_THROW(ReadJson(text), JsonSyntaxError);
  }
}

TEST(JsonReader, ValidDocumentsAsNlohmann) {
  const std::vector<std::string> docs = {"0",
                                         "-0",
                                         "1",
                                         "-1",
                                         "0.5",
                                         "-0.0",
                                         "1e5",
                                         "1E+5",
                                         "-1.5e-3",
                                         "2.5E-0",
                                         "18446744073709551615",
                                         "18446744073709551616",
                                         "-9223372036854775808",
                                         "-9223372036854775809",
                                         "9223372036854775807",
                                         "9223372036854775808",
                                         "123456789012345678901234567890",
                                         "1e-400",
                                         "-1e-400",
                                         "5e-324",
                                         "4.9406564584124654e-324",
                                         "2.2250738585072014e-308",
                                         "2.2250738585072011e-308",
                                         "1.7976931348623157e308",
                                         "0.1",
                                         "0.30000000000000004",
                                         "77.07499999999983",
                                         "3.14159265358979323846264338327950288",
                                         "true",
                                         "false",
                                         "null",
                                         "\"\"",
                                         "\"abc\"",
                                         R"("a\"b\\c\/d\b\f\n\r\t")",
                                         R"("\u00e9\u20AC\ud83d\ude00\u0000")",
                                         "\"\xC2\xB0\xC2\xB5 \xE2\x82\xAC \xF0\x9F\x98\x80\"",
                                         "\"\x7F\"",
                                         "[]",
                                         "{}",
                                         "[ ]",
                                         "{ }",
                                         " \t\r\n[1, 2 ,3]\n",
                                         "[[[[]]], {}]",
                                         R"({"a": 1, "b": [true, null], "c": {"d": "e"}})",
                                         R"({"z": 1, "a": 2, "m": 3})",
                                         R"({"k": 1, "k": 2})",
                                         R"({"k": 1, "x": 0, "k": [2]})",
                                         "\xEF\xBB\xBF{\"bom\": 1}",
                                         "[1e308, -1e308, 1.0e+2, 0e0, -0E-0]"};
  for (const std::string& d : docs) ExpectLikeNlohmann(d);
  // Objects beyond 16 members (duplicates found by sorting), with and
  // without a repeated name, the repeat first, last and in between.
  for (int repeat : {-1, 0, 7, 19}) {
    std::string text = "{";
    for (int i = 0; i < 20; ++i) {
      text += (i ? ", \"m" : "\"m") + std::to_string(i) + "\": " + std::to_string(i);
    }
    if (repeat >= 0) text += ", \"m" + std::to_string(repeat) + "\": [\"again\"]";
    ExpectLikeNlohmann(text + "}");
  }
}

TEST(JsonReader, InvalidDocumentsRejected) {
  const std::vector<std::string> docs = {"",
                                         " ",
                                         "{",
                                         "}",
                                         "[",
                                         "]",
                                         "[1,]",
                                         "[,1]",
                                         "{\"a\":1,}",
                                         "{\"a\" 1}",
                                         "{1: 2}",
                                         "{\"a\":}",
                                         "01",
                                         "-01",
                                         "1.",
                                         ".5",
                                         "+1",
                                         "-",
                                         "1e",
                                         "1e+",
                                         "1.e5",
                                         "0x10",
                                         "NaN",
                                         "Infinity",
                                         "-Infinity",
                                         "1e999",
                                         "-1e400",
                                         "tru",
                                         "nul",
                                         "fals",
                                         "truex",
                                         "\"abc",
                                         "\"\\x\"",
                                         "\"\\u12\"",
                                         "\"\\u12g4\"",
                                         "\"\\ud800\"",
                                         "\"\\ud800\\u0041\"",
                                         "\"\\udc00\"",
                                         "\"\x01\"",
                                         "\"a\nb\"",
                                         "\"\xC0\xAF\"",
                                         "\"\xC1\xBF\"",
                                         "\"\xE0\x80\xAF\"",
                                         "\"\xED\xA0\x80\"",
                                         "\"\xF4\x90\x80\x80\"",
                                         "\"\xF5\x80\x80\x80\"",
                                         "\"\xFF\"",
                                         "\"\xC3\"",
                                         "\"\xE2\x82\"",
                                         "[1] 2",
                                         "[1]]",
                                         "{} {}",
                                         "\xEF\xBB",
                                         "\xEF\xBB\xBF",
                                         "'a'",
                                         "[1 2]",
                                         "{\"a\":1 \"b\":2}",
                                         "/* c */ 1",
                                         "[1] // c"};
  for (const std::string& d : docs) ExpectLikeNlohmann(d);
}

TEST(JsonReader, ErrorsSayLineAndColumn) {
  try {
    ReadJson("{\n  \"a\": [1, 2],\n  \"b\": 01\n}");
    FAIL() << "no error";
  } catch (const JsonSyntaxError& e) {
    EXPECT_EQ(e.line(), 3);
    EXPECT_EQ(e.column(), 9);
    EXPECT_NE(std::string(e.what()).find("line 3, column 9: "), std::string::npos) << e.what();
    EXPECT_NE(e.message().find("leading zero"), std::string::npos) << e.message();
  }
  try {
    ReadJson("[1,\n2,\n\"unterminated");
    FAIL() << "no error";
  } catch (const JsonSyntaxError& e) {
    EXPECT_EQ(e.line(), 3);
    EXPECT_EQ(e.column(), 1);  // the opening quote
  }
}

TEST(JsonReader, OverflowNamesTheNumberBriefly) {
  try {
    ReadJson("[1e999]");
    FAIL() << "no error";
  } catch (const JsonSyntaxError& e) {
    EXPECT_EQ(e.message(), "number 1e999 overflows a double");
    EXPECT_EQ(e.column(), 2);
  }
  try {
    ReadJson("1" + std::string(100000, '0') + "e999");
    FAIL() << "no error";
  } catch (const JsonSyntaxError& e) {
    EXPECT_EQ(e.message(), "number 1" + std::string(39, '0') + "... overflows a double");
  }
}

TEST(JsonReader, DepthIsLimited) {
  const std::string ok(kMaxJsonDepth, '[');
  EXPECT_NO_THROW(ReadJson(ok + std::string(kMaxJsonDepth, ']')));
  const std::string deep(kMaxJsonDepth + 1, '[');
  EXPECT_THROW(ReadJson(deep + std::string(kMaxJsonDepth + 1, ']')), JsonSyntaxError);
  // No stack overflow on a hostile file.
  EXPECT_THROW(ReadJson(std::string(1 << 20, '[')), JsonSyntaxError);
}

// Random documents, written by nlohmann (compact and indented), read back
// the same; then every one of them with bytes changed, inserted or removed:
// accepted or rejected as nlohmann does, and the same tree when accepted.
TEST(JsonReader, RandomAndMutatedDocumentsAsNlohmann) {
  std::mt19937_64 rng(20261220);
  const std::string alphabet = "{}[],:\"\\ -+.0123456789eEtrufalsn\x01\n\xC2\xB0\xFF";
  for (int trial = 0; trial < 400; ++trial) {
    const Json doc = testing::RandomValue(rng, 0);
    for (const std::string& text : {doc.dump(), doc.dump(1), doc.dump(-1, ' ', true)}) {
      Json got;
      ASSERT_NO_THROW(got = ReadJson(text)) << text;
      ASSERT_TRUE(SameDocument(got, Json::parse(text))) << text;
      for (int m = 0; m < 8; ++m) {
        std::string bad = text;
        const size_t at = bad.empty() ? 0 : rng() % bad.size();
        switch (rng() % 3) {
          case 0:
            if (!bad.empty()) bad[at] = alphabet[rng() % alphabet.size()];
            break;
          case 1:
            bad.insert(bad.begin() + static_cast<long>(at), alphabet[rng() % alphabet.size()]);
            break;
          default:
            if (!bad.empty()) bad.erase(at, 1 + rng() % 3);
        }
        ExpectLikeNlohmann(bad);
        if (::testing::Test::HasFailure()) return;
      }
    }
  }
}

// JSON files of the repository: the sample sweep's truth and the sensor
// profiles.
TEST(JsonReader, RepositoryFilesAsNlohmann) {
  const std::string root = std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/";
  for (const char* name : {"sample/truth.json", "profiles/adxl345_itg3200.json",
                           "profiles/icm42688p.json", "profiles/xsens_mti.json"}) {
    std::ifstream in(root + name, std::ios::binary);
    ASSERT_TRUE(in) << root + name;
    std::stringstream s;
    s << in.rdbuf();
    ExpectLikeNlohmann(s.str());
  }
}

}  // namespace
}  // namespace chambercal
