#include "core/json_writer.h"

#include <gtest/gtest.h>

#include <limits>
#include <random>
#include <string>

#include "core/json_test_util.h"

namespace chambercal {
namespace {

using Json = nlohmann::ordered_json;

// The text the artifacts were written as before the writer.
std::string Dumped(const Json& j) {
  return j.dump(1, ' ', false, Json::error_handler_t::replace) + "\n";
}

void Write(const Json& j, JsonWriter* w) {
  switch (j.type()) {
    case Json::value_t::null:
      w->Null();
      break;
    case Json::value_t::boolean:
      w->Bool(j.get<bool>());
      break;
    case Json::value_t::number_integer:
      w->Int(j.get<long long>());
      break;
    case Json::value_t::number_unsigned:
      w->UInt(j.get<unsigned long long>());
      break;
    case Json::value_t::number_float:
      w->Double(j.get<double>());
      break;
    case Json::value_t::string:
      w->String(j.get_ref<const std::string&>());
      break;
    case Json::value_t::array:
      w->BeginArray();
      for (const Json& v : j) Write(v, w);
      w->EndArray();
      break;
    case Json::value_t::object:
      w->BeginObject();
      for (auto it = j.begin(); it != j.end(); ++it) {
        w->Key(it.key());
        Write(it.value(), w);
      }
      w->EndObject();
      break;
    default:
      FAIL() << "unexpected type " << j.type_name();
  }
}

std::string Written(const Json& j) {
  JsonWriter w;
  Write(j, &w);
  EXPECT_FALSE(w.non_finite());
  return w.Finish();
}

TEST(JsonWriter, FixedDocumentsAsNlohmann) {
  for (const char* text :
       {"{}", "[]", "0", "-0.0", "1.5e-300", "\"\"", "{\"a\":{},\"b\":[],\"c\":[{}],\"d\":[[]]}",
        "{\"k\":[1,-2,3.25,true,false,null,\"x\\\"y\\\\z\\n\\u0001\\u001f\\u007f\"]}",
        "[18446744073709551615,-9223372036854775808,1e308,-4.9e-324,0.1,100,1e16,123456789012]",
        "{\"\\u00b0C\":\"\\u20ac\\ud83d\\ude00\",\"\\t\":{\"deep\":[[[{\"x\":1}]]]}}"}) {
    const Json j = Json::parse(text);
    EXPECT_EQ(Written(j), Dumped(j)) << text;
  }
}

TEST(JsonWriter, InvalidUtf8IsReplacedAsNlohmannDoes) {
  for (const std::string& s :
       {std::string("M\xfcller"), std::string("\xC3"), std::string("a\xE2\x82"),
        std::string("\xF0\x9F\x98"), std::string("\xFF\xFE ok"), std::string("\xC0\xAF")}) {
    Json j = Json::object();
    j[s] = s;
    j["list"] = Json::array({s, 1, s});
    EXPECT_EQ(Written(j), Dumped(j)) << s;
  }
}

TEST(JsonWriter, RandomDocumentsAsNlohmann) {
  std::mt19937_64 rng(20261222);
  for (int i = 0; i < 2000; ++i) {
    const Json j = testing::RandomValue(rng, 0);
    ASSERT_EQ(Written(j), Dumped(j)) << j.dump();
  }
}

TEST(JsonWriter, FirstNonFiniteNumberIsNamedByItsPointer) {
  JsonWriter w;
  w.BeginObject().Field("a", 1.0).Key("plateaus").BeginArray();
  w.BeginObject().Field("cost", 2.0).EndObject();
  w.BeginObject().Key("cov").BeginArray().Double(0).Double(
      std::numeric_limits<double>::quiet_NaN());
  w.EndArray().Field("cost", std::numeric_limits<double>::infinity()).EndObject();
  w.EndArray().EndObject();
  ASSERT_TRUE(w.non_finite());
  EXPECT_EQ(w.non_finite_pointer(), "/plateaus/1/cov/1");
  // Written as null, as nlohmann does.
  EXPECT_NE(w.Finish().find("null"), std::string::npos);

  JsonWriter top;
  top.Double(-std::numeric_limits<double>::infinity());
  ASSERT_TRUE(top.non_finite());
  EXPECT_EQ(top.non_finite_pointer(), "");
}

}  // namespace
}  // namespace chambercal
