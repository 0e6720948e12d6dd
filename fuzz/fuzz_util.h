// Shared checks of the fuzz targets.
//
// A parser under fuzzing may either return a value or throw chambercal::Error
// of kind kInput (bad data; the message must name the file). Anything else is a
// finding: another exception kind escaping a parser (libFuzzer reports an
// uncaught exception as a crash), an Error of another kind, or a sanitizer
// report (out-of-bounds access, overflow, undefined behaviour).
#pragma once

#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "core/error.h"

namespace chambercal::fuzz {

// The file name the fuzz targets pass to the parsers.
inline constexpr const char* kFuzzPath = "fuzz-input";

[[noreturn]] inline void Fail(const std::string& what) {
  std::fprintf(stderr, "FUZZ INVARIANT VIOLATED: %s\n", what.c_str());
  std::abort();
}

// An error a parser may throw for bad input: kInput, naming the input file
// (`path`, by default kFuzzPath), on one line.
inline void CheckInputError(const Error& e, const std::string& path = kFuzzPath) {
  if (e.kind() != ErrorKind::kInput) {
    Fail(std::string("parser threw a non-input error: ") + e.what());
  }
  if (e.where().file != path) {
    Fail(std::string("input error does not name the file: ") + e.what());
  }
  const std::string what = e.what();
  if (what.find('\n') != std::string::npos) {
    Fail("error message spans several lines: " + what);
  }
}

// The readers take a path: `size` bytes at `data` as an anonymous
// in-memory file (no disk), open as the returned descriptor; its path is
// "/proc/self/fd/<fd>". The caller closes it.
inline int MemoryFile(const uint8_t* data, size_t size) {
  const int fd = ::memfd_create("chambercal-fuzz", MFD_CLOEXEC);
  if (fd < 0) Fail("memfd_create failed");
  size_t done = 0;
  while (done < size) {
    const ssize_t w = ::write(fd, data + done, size - done);
    if (w <= 0) Fail("write to memfd failed");
    done += static_cast<size_t>(w);
  }
  return fd;
}

}  // namespace chambercal::fuzz
