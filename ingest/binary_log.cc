// ChunkedFile and BinaryRows (binary_log.h).
#include "ingest/binary_log.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <limits>
#include <utility>

namespace chambercal::ingest {
namespace {

// Rows per batch.
constexpr size_t kBatchRows = 4096;

}  // namespace

std::string ShownName(std::string_view name) {
  return name.size() <= 64 ? std::string(name) : std::string(name.substr(0, 64)) + "...";
}

// ---------------------------------------------------------------- file
ChunkedFile::ChunkedFile(const std::string& path, size_t chunk)
    : path_(path), buf_(new char[chunk]), capacity_(chunk) {
  fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) {
    throw Error(ErrorKind::kIo, "cannot open " + path + ": " + std::strerror(errno),
                "check the path and its permissions");
  }
  struct stat st {};
  if (::fstat(fd_, &st) == 0) size_ = static_cast<long long>(st.st_size);
}

ChunkedFile::~ChunkedFile() { ::close(fd_); }

bool ChunkedFile::Ensure(size_t n) {
  if (end_ - begin_ >= n) return true;
  if (n > capacity_) {
    std::unique_ptr<char[]> grown(new char[n]);
    std::memcpy(grown.get(), buf_.get() + begin_, end_ - begin_);
    buf_ = std::move(grown);
    capacity_ = n;
  } else {
    std::memmove(buf_.get(), buf_.get() + begin_, end_ - begin_);
  }
  buf_offset_ += static_cast<long long>(begin_);
  end_ -= begin_;
  begin_ = 0;
  while (end_ < n) {
    const ssize_t got = ::read(fd_, buf_.get() + end_, capacity_ - end_);
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) {
      throw Error(ErrorKind::kIo, "cannot read " + path_ + ": " + std::strerror(errno),
                  "check the file and the disk");
    }
    if (got == 0) return false;
    end_ += static_cast<size_t>(got);
  }
  return true;
}

void ChunkedFile::Seek(long long offset) {
  if (offset <= consumed()) {
    begin_ = static_cast<size_t>(offset - buf_offset_);
    return;
  }
  if (::lseek(fd_, offset, SEEK_SET) < 0) {
    throw Error(ErrorKind::kIo, "cannot seek in " + path_ + ": " + std::strerror(errno));
  }
  buf_offset_ = offset;
  begin_ = end_ = 0;
}

bool FileStartsWith(const std::string& path, std::string_view magic) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  std::string head(magic.size(), '\0');
  const ssize_t got = ::read(fd, head.data(), head.size());
  ::close(fd);
  return got == static_cast<ssize_t>(head.size()) && head == magic;
}

// ---------------------------------------------------------------- rows
BinaryRows::BinaryRows(std::string path, std::string what, bool skip, bool report_damage)
    : path_(std::move(path)), what_(std::move(what)), skip_(skip), report_damage_(report_damage) {}

BinaryRows::~BinaryRows() = default;

void BinaryRows::SetHeader(const std::string& path, long long file_bytes,
                           const std::vector<std::pair<Field, std::string>>& columns,
                           LogHeader* header) {
  header->path = path;
  header->gzip = false;
  header->file_bytes = file_bytes;
  header->column_of.fill(-1);
  header->columns.clear();
  for (const auto& [field, name] : columns) {
    header->column_of[static_cast<int>(field)] = static_cast<int>(header->columns.size());
    header->columns.push_back(name);
  }
}

const RowBatch* BinaryRows::Next() {
  if (pending_) throw *pending_;
  if (finished_) return nullptr;
  batch_.rows.clear();
  batch_.skipped.clear();
  batch_.first_line = 0;
  batch_.text = {};
  ++batch_.seq;
  base_ = -1;
  Sample s;
  bool end = false;
  while (batch_.rows.size() + batch_.skipped.size() < kBatchRows) {
    if (held_) {
      s = *std::exchange(held_, std::nullopt);
    } else if (!NextSample(&s)) {
      end = true;
      break;
    }
    if (base_ < 0) base_ = s.offset;
    if (s.offset - base_ > std::numeric_limits<uint32_t>::max()) {
      held_ = s;
      break;
    }
    AddRow(s);
  }
  if (end) {
    finished_ = true;
    if (const std::optional<Error>& d = Damage()) {
      if (!skip_) {
        pending_ = *d;
        if (batch_.rows.empty()) throw *d;
      } else if (report_damage_) {
        SkippedLine line;
        line.rows_before = static_cast<uint32_t>(batch_.rows.size());
        line.reason = BadLineReason::kDamaged;
        line.message = d->message();
        batch_.skipped.push_back(std::move(line));
      }
    }
  }
  if (batch_.rows.empty() && batch_.skipped.empty()) return nullptr;
  return &batch_;
}

// One sample as a row; a value that is not finite is a bad row.
void BinaryRows::AddRow(const Sample& s) {
  bool finite = std::isfinite(s.row.temp_c);
  for (double v : s.row.v) finite = finite && std::isfinite(v);
  if (!finite) {
    const std::string message = what_ + " sample with a value that is not a finite number" +
                                " at byte offset " + std::to_string(s.offset);
    if (!skip_) {
      ThrowInput({path_, 0, 0}, message,
                 "the sensor reported NaN or Inf; keep the other samples with --bad-rows skip");
    }
    SkippedLine line;
    line.rows_before = static_cast<uint32_t>(batch_.rows.size());
    line.reason = BadLineReason::kNonFinite;
    line.message = message;
    batch_.skipped.push_back(std::move(line));
    return;
  }
  LogRow row = s.row;
  row.line_in_block = static_cast<uint32_t>(batch_.rows.size() + batch_.skipped.size());
  row.offset = static_cast<uint32_t>(s.offset - base_);
  batch_.rows.emplace_back(row);
}

}  // namespace chambercal::ingest
