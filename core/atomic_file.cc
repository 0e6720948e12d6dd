#include "core/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include "core/error.h"

namespace chambercal {
namespace {

std::string TempNameFor(const std::string& target) {
  static std::atomic<unsigned> counter{0};
  const std::filesystem::path p(target);
  std::string name = "." + p.filename().string() + ".tmp." + std::to_string(::getpid()) + "." +
                     std::to_string(counter++);
  return (p.parent_path() / name).string();
}

std::string ErrnoText() { return std::strerror(errno); }

}  // namespace

AtomicFile::AtomicFile(std::string target_path) : target_(std::move(target_path)) {
  if (target_.empty()) throw Error(ErrorKind::kUsage, "empty output path", "pass -o FILE");
  temp_ = TempNameFor(target_);
  file_ = std::fopen(temp_.c_str(), "wb");
  if (file_ == nullptr) {
    ThrowIo(target_, "cannot create output file: " + ErrnoText(),
            "check that the folder exists and is writable");
  }
  static constexpr size_t kBufferBytes = 1 << 20;
  std::setvbuf(file_, nullptr, _IOFBF, kBufferBytes);
}

AtomicFile::~AtomicFile() {
  if (file_ != nullptr) std::fclose(file_);
  if (!committed_) std::remove(temp_.c_str());
}

void AtomicFile::Write(std::string_view bytes) {
  if (bytes.empty()) return;
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size()) {
    ThrowIo(target_, "write failed: " + ErrnoText(), "check free disk space");
  }
}

void AtomicFile::Commit() {
  if (std::fflush(file_) != 0 || ::fsync(::fileno(file_)) != 0) {
    ThrowIo(target_, "flush failed: " + ErrnoText(), "check free disk space");
  }
  if (std::fclose(file_) != 0) {
    file_ = nullptr;
    ThrowIo(target_, "close failed: " + ErrnoText());
  }
  file_ = nullptr;
  if (std::rename(temp_.c_str(), target_.c_str()) != 0) {
    ThrowIo(target_, "cannot move output into place: " + ErrnoText());
  }
  committed_ = true;
  // Make the rename durable too.
  const std::string dir = std::filesystem::path(target_).parent_path().string();
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

void WriteFileAtomic(const std::string& path, std::string_view bytes) {
  AtomicFile f(path);
  f.Write(bytes);
  f.Commit();
}

std::string ReadFile(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    ThrowIo(path, "is a folder, not a file", "pass the file inside it");
  }
  // read(2) rather than a stream: `ss << in.rdbuf()` ends silently on a read
  // error, so an unreadable file looked empty ("pose plan is empty").
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) ThrowIo(path, "cannot open for reading: " + ErrnoText(), "check the path and permissions");
  std::string out;
  char buf[1 << 16];
  while (true) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string why = ErrnoText();
      ::close(fd);
      ThrowIo(path, "read failed: " + why, "check the file and the disk");
    }
    if (n == 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  return out;
}

void MakeDirectories(const std::string& path) {
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) ThrowIo(path, "cannot create folder: " + ec.message(), "check permissions");
}

}  // namespace chambercal
