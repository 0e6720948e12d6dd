// Appends a value's little-endian bytes (the binary log writers' formats are
// little-endian, as every target here).
#pragma once

#include <cstring>
#include <string>

namespace chambercal {

template <typename T>
void PutLe(std::string* out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out->append(b, sizeof(T));
}

}  // namespace chambercal
