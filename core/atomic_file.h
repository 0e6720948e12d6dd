// Atomic output files. Every artifact is written to a temporary file in the
// target's folder, flushed to disk (fsync) and renamed over the target, so a
// failed or killed stage leaves either the previous target or none, never a
// half-written file that Make would take as up to date.
#pragma once

#include <cstdio>
#include <string>
#include <string_view>

namespace chambercal {

// Streaming writer for large outputs (CSV logs). Write() appends; Commit()
// fsyncs and renames into place. Destroying an uncommitted AtomicFile removes
// the temporary file. All failures throw chambercal::Error (kIo).
class AtomicFile {
 public:
  explicit AtomicFile(std::string target_path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void Write(std::string_view bytes);
  void Commit();
  const std::string& target() const { return target_; }

 private:
  std::string target_;
  std::string temp_;
  std::FILE* file_ = nullptr;
  bool committed_ = false;
};

// Writes `bytes` to `path` atomically.
void WriteFileAtomic(const std::string& path, std::string_view bytes);

// Reads a whole file; throws kIo with the path when it cannot be read.
std::string ReadFile(const std::string& path);

// Creates a directory and its parents; throws kIo on failure.
void MakeDirectories(const std::string& path);

}  // namespace chambercal
