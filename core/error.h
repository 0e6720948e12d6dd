// Error type shared by all stages. Libraries throw chambercal::Error; only the
// command line catches it, prints Error::what() on one line and maps kind() to
// the process exit code (see ExitCode()).
#pragma once

#include <stdexcept>
#include <string>

namespace chambercal {

enum class ErrorKind {
  kUsage,      // bad command line or options (exit 2)
  kInput,      // malformed or inconsistent input data (exit 3)
  kIo,         // file missing, unreadable, unwritable (exit 4)
  kNumerical,  // estimation failed: not observable, did not converge (exit 5)
  kInternal,   // a bug (exit 70)
};

// Where in an input file the problem is. line and column are 1-based; 0 means
// "not applicable".
struct SourceLocation {
  std::string file;
  long long line = 0;
  int column = 0;
};

class Error : public std::runtime_error {
 public:
  // `message` says what is wrong, `hint` what the user can do about it.
  Error(ErrorKind kind, const std::string& message, const std::string& hint = {},
        SourceLocation where = {});

  ErrorKind kind() const { return kind_; }
  const SourceLocation& where() const { return where_; }
  const std::string& message() const { return message_; }
  const std::string& hint() const { return hint_; }

 private:
  ErrorKind kind_;
  std::string message_;
  std::string hint_;
  SourceLocation where_;
};

// Process exit code for an error kind.
int ExitCode(ErrorKind kind);

// Short stable name of the kind ("usage", "input", "io", "numerical", "internal"),
// printed as the message class on stderr.
const char* ErrorKindName(ErrorKind kind);

// Convenience constructors.
[[noreturn]] void ThrowInput(const SourceLocation& where, const std::string& message,
                             const std::string& hint = {});
[[noreturn]] void ThrowIo(const std::string& file, const std::string& message,
                          const std::string& hint = {});

}  // namespace chambercal
