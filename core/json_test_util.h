// Test helper shared by the JSON reader and writer tests.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

namespace chambercal::testing {

// A random document: all value types, nested up to about 5 levels, strings
// with escapes and multi-byte UTF-8, objects with repeated names.
inline nlohmann::ordered_json RandomValue(std::mt19937_64& rng, int depth) {
  using Json = nlohmann::ordered_json;
  std::uniform_int_distribution<int> kind(0, depth > 3 ? 5 : 7);
  switch (kind(rng)) {
    case 0:
      return nullptr;
    case 1:
      return rng() % 2 == 0;
    case 2:
      return static_cast<int64_t>(rng()) >> (rng() % 64);
    case 3:
      return static_cast<uint64_t>(rng()) >> (rng() % 64);
    case 4: {
      double v;
      do {
        const uint64_t bits = rng();
        std::memcpy(&v, &bits, sizeof v);
      } while (!std::isfinite(v));
      if (rng() % 2) v = std::ldexp(static_cast<double>(rng() % 100000) - 50000, -(rng() % 20));
      return v;
    }
    case 5: {
      static const std::vector<std::string> pieces = {"a",
                                                      "Z",
                                                      " ",
                                                      "\"",
                                                      "\\",
                                                      "/",
                                                      "\n",
                                                      "\t",
                                                      "\x01",
                                                      "\x1F",
                                                      "\xC2\xB0",
                                                      "\xE2\x82\xAC",
                                                      "\xF0\x9F\x98\x80",
                                                      "temp_c",
                                                      "k_x",
                                                      "\x7F"};
      std::string s;
      const int n = static_cast<int>(rng() % 6);
      for (int i = 0; i < n; ++i) s += pieces[rng() % pieces.size()];
      return s;
    }
    case 6: {
      Json a = Json::array();
      const int n = static_cast<int>(rng() % 5);
      for (int i = 0; i < n; ++i) a.push_back(RandomValue(rng, depth + 1));
      return a;
    }
    default: {
      Json o = Json::object();
      const int n = static_cast<int>(rng() % 5);
      for (int i = 0; i < n; ++i) o["k" + std::to_string(rng() % 7)] = RandomValue(rng, depth + 1);
      return o;
    }
  }
}

}  // namespace chambercal::testing
