#include "core/error.h"

namespace chambercal {
namespace {

std::string Compose(ErrorKind kind, const std::string& message, const std::string& hint,
                    const SourceLocation& where) {
  std::string s;
  if (!where.file.empty()) {
    s.append(where.file);
    if (where.line > 0) s.append(":").append(std::to_string(where.line));
    if (where.line > 0 && where.column > 0) s.append(":").append(std::to_string(where.column));
    s.append(": ");
  }
  s.append(ErrorKindName(kind)).append(" error: ").append(message);
  if (!hint.empty()) s.append(" (").append(hint).append(")");
  return s;
}

}  // namespace

Error::Error(ErrorKind kind, const std::string& message, const std::string& hint,
             SourceLocation where)
    : std::runtime_error(Compose(kind, message, hint, where)),
      kind_(kind),
      message_(message),
      hint_(hint),
      where_(std::move(where)) {}

int ExitCode(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::kUsage: return 2;
    case ErrorKind::kInput: return 3;
    case ErrorKind::kIo: return 4;
    case ErrorKind::kNumerical: return 5;
    case ErrorKind::kInternal: return 70;
  }
  return 70;
}

const char* ErrorKindName(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::kUsage: return "usage";
    case ErrorKind::kInput: return "input";
    case ErrorKind::kIo: return "io";
    case ErrorKind::kNumerical: return "numerical";
    case ErrorKind::kInternal: return "internal";
  }
  return "internal";
}

void ThrowInput(const SourceLocation& where, const std::string& message, const std::string& hint) {
  throw Error(ErrorKind::kInput, message, hint, where);
}

void ThrowIo(const std::string& file, const std::string& message, const std::string& hint) {
  throw Error(ErrorKind::kIo, message, hint, SourceLocation{file, 0, 0});
}

}  // namespace chambercal
