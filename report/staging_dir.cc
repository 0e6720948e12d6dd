#include "report/staging_dir.h"

#include <fcntl.h>
#include <stdio.h>  // renameat2, RENAME_EXCHANGE (glibc >= 2.28)
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <system_error>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"

namespace chambercal::report {
namespace fs = std::filesystem;
namespace {

std::string ErrnoText() { return std::strerror(errno); }

void FsyncPath(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

// Creates <parent>/.<name>.<tag>-XXXXXX and returns its path.
std::string MakeSibling(const fs::path& target, const char* tag) {
  const fs::path parent = target.parent_path().empty() ? fs::path(".") : target.parent_path();
  std::string templ =
      (parent / ("." + target.filename().string() + "." + tag + "-XXXXXX")).string();
  std::vector<char> buf(templ.begin(), templ.end());
  buf.push_back('\0');
  if (::mkdtemp(buf.data()) == nullptr) {
    ThrowIo(target.string(), "cannot create a temporary folder beside the output: " + ErrnoText(),
            "check that the parent folder is writable");
  }
  return std::string(buf.data());
}

fs::path Normalised(const std::string& target) {
  fs::path p = fs::path(target).lexically_normal();
  // "report/" -> "report": the folder itself, not an empty file name inside it.
  if (p.filename().empty()) p = p.parent_path();
  return p;
}

}  // namespace

StagingDirectory::StagingDirectory(std::string target) {
  if (target.empty()) throw Error(ErrorKind::kUsage, "empty output folder", "pass -o FOLDER");
  const fs::path t = Normalised(target);
  if (t.empty() || t.filename() == "." || t.filename() == "..") {
    throw Error(ErrorKind::kUsage, "output folder '" + target + "' names no folder of its own",
                "pass a new folder name, e.g. -o report");
  }
  target_ = t.string();
  std::error_code ec;
  const fs::file_status st = fs::symlink_status(t, ec);
  if (fs::exists(st)) {
    if (!fs::is_directory(st)) {
      ThrowIo(target_, "output exists and is not a folder", "remove it or choose another -o");
    }
    const bool empty = fs::is_empty(t, ec);
    if (!empty && !fs::exists(t / kReportMarkerFile, ec)) {
      ThrowIo(target_,
              "output folder exists and is not a chambercal report (no " +
                  std::string(kReportMarkerFile) + ")",
              "refusing to replace it; choose another -o or remove the folder");
    }
  }
  if (!t.parent_path().empty()) MakeDirectories(t.parent_path().string());
  staging_ = MakeSibling(t, "tmp");
  // mkdtemp() makes the folder 0700; the report is a folder like any other
  // (0777 less the umask), so that a web server or a colleague can read it.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  if (::chmod(staging_.c_str(), 0777 & ~mask) != 0) {
    const std::string why = ErrnoText();
    fs::remove_all(staging_, ec);
    ThrowIo(staging_, "cannot set the permissions of the new report folder: " + why);
  }
}

StagingDirectory::~StagingDirectory() {
  if (!committed_ && !staging_.empty()) {
    std::error_code ec;
    fs::remove_all(staging_, ec);
  }
}

std::string StagingDirectory::File(const std::string& name) const { return staging_ + "/" + name; }

void StagingDirectory::Commit() {
  WriteFileAtomic(File(kReportMarkerFile), "chambercal report folder\n");
  FsyncPath(staging_);
  const fs::path t(target_);
  std::error_code ec;
  if (fs::exists(fs::symlink_status(t, ec))) {
    if (::renameat2(AT_FDCWD, staging_.c_str(), AT_FDCWD, target_.c_str(), RENAME_EXCHANGE) == 0) {
      // staging_ now holds the previous report.
      committed_ = true;
      fs::remove_all(staging_, ec);
    } else if (errno == EINVAL || errno == ENOSYS || errno == ENOTSUP) {
      // File system without RENAME_EXCHANGE: two renames, the old report
      // kept aside until the new one is in place.
      const std::string old = MakeSibling(t, "old");
      if (std::rename(target_.c_str(), (old + "/report").c_str()) != 0) {
        fs::remove_all(old, ec);
        ThrowIo(target_, "cannot move the previous report aside: " + ErrnoText());
      }
      if (std::rename(staging_.c_str(), target_.c_str()) != 0) {
        const std::string why = ErrnoText();
        std::rename((old + "/report").c_str(), target_.c_str());
        fs::remove_all(old, ec);
        ThrowIo(target_, "cannot move the report into place: " + why);
      }
      committed_ = true;
      fs::remove_all(old, ec);
    } else {
      ThrowIo(target_, "cannot replace the previous report: " + ErrnoText());
    }
  } else {
    if (std::rename(staging_.c_str(), target_.c_str()) != 0) {
      ThrowIo(target_, "cannot move the report into place: " + ErrnoText());
    }
    committed_ = true;
  }
  const fs::path parent = t.parent_path().empty() ? fs::path(".") : t.parent_path();
  FsyncPath(parent.string());
}

}  // namespace chambercal::report
