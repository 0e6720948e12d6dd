#include "ingest/log_reader.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>
#if defined(CHAMBERCAL_HAVE_ISAL)
#include <isa-l/igzip_lib.h>
#endif

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <condition_variable>
#include <cstddef>
#include <cstdio>
#include <cstring>
#include <deque>
#include <exception>
#include <mutex>
#include <new>
#include <thread>
#include <utility>

#include "core/text_util.h"
#include "ingest/dataflash_reader.h"
#include "ingest/large_buffer.h"
#include "ingest/parse_block.h"
#include "ingest/ulog_reader.h"

namespace chambercal::ingest {

const char* BadLinesName(BadLines mode) { return mode == BadLines::kSkip ? "skip" : "fail"; }

bool ParseBadLines(const std::string& name, BadLines* mode) {
  if (name != "fail" && name != "skip") return false;
  *mode = name == "skip" ? BadLines::kSkip : BadLines::kFail;
  return true;
}

const char* BadLineReasonName(BadLineReason reason) {
  switch (reason) {
    case BadLineReason::kTooFewFields:
      return "too_few_fields";
    case BadLineReason::kTooManyFields:
      return "too_many_fields";
    case BadLineReason::kNotANumber:
      return "not_a_number";
    case BadLineReason::kNonFinite:
      return "non_finite";
    case BadLineReason::kBadPoseId:
      return "bad_pose_id";
    case BadLineReason::kBinary:
      return "binary_data";
    case BadLineReason::kCutShort:
      return "cut_short_last_line";
    case BadLineReason::kDamaged:
      return "damaged_binary_log";
    case BadLineReason::kLongLine:
      return "long_line";
  }
  return "";
}

const char* FieldName(Field f) {
  static const char* kNames[kNumFields] = {"t",  "temp_c", "ax", "ay",   "az",
                                           "gx", "gy",     "gz", "pose", "chamber_c"};
  return kNames[static_cast<int>(f)];
}

ColumnMapping ColumnMapping::ImuTk(Field sensor_first_field) {
  ColumnMapping m;
  m.delimiter = ' ';
  m.header = false;
  for (auto& s : m.source) s = "-";
  m.source[static_cast<int>(Field::kT)] = "#1";
  const int first = static_cast<int>(sensor_first_field);
  for (int i = 0; i < 3; ++i) m.source[first + i] = "#" + std::to_string(i + 2);
  return m;
}

namespace {

// ------------------------------------------------------------ byte sources
class ByteSource {
 public:
  virtual ~ByteSource() = default;
  // Reads up to n bytes; 0 at the end. Throws on failure.
  virtual size_t Read(char* dst, size_t n) = 0;
  virtual long long Consumed() const = 0;
  // A short Read is the end of the input, unless the source failed after
  // delivering data: then the next Read throws the error.
  virtual bool ErrorPending() const { return false; }
};

// Reads up to n bytes of fd into dst, fewer only at the end of the file.
size_t ReadFull(int fd, const std::string& path, void* dst, size_t n) {
  size_t got = 0;
  while (got < n) {
    const ssize_t r = ::read(fd, static_cast<char*>(dst) + got, n - got);
    if (r < 0) {
      if (errno == EINTR) continue;
      ThrowIo(path, std::string("read failed: ") + std::strerror(errno));
    }
    if (r == 0) break;
    got += static_cast<size_t>(r);
  }
  return got;
}

// The error of a gzip stream that cannot be decompressed (both decoders).
[[noreturn]] void ThrowGzipDamage(const std::string& path, const std::string& detail) {
  ThrowInput({path, 0, 0}, "gzip data is damaged or truncated: " + detail,
             "the file was cut short or corrupted in transfer; copy it again or decompress it "
             "with gzip -t to check");
}

class FdSource : public ByteSource {
 public:
  FdSource(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  ~FdSource() override { ::close(fd_); }
  size_t Read(char* dst, size_t n) override {
    const size_t got = ReadFull(fd_, path_, dst, n);
    consumed_.fetch_add(static_cast<long long>(got), std::memory_order_relaxed);
    return got;
  }
  long long Consumed() const override { return consumed_.load(std::memory_order_relaxed); }

 private:
  int fd_;
  std::string path_;
  std::atomic<long long> consumed_{0};
};

class GzSource : public ByteSource {
 public:
  GzSource(int fd, std::string path) : path_(std::move(path)) {
    gz_ = gzdopen(fd, "rb");
    if (gz_ == nullptr) {
      ::close(fd);
      ThrowIo(path_, "cannot open gzip stream");
    }
    gzbuffer(gz_, kBuffer);
  }
  ~GzSource() override { gzclose(gz_); }
  // A damaged or truncated stream yields every byte zlib decompressed before
  // the damage, and the error on the next call: where the data ends (and so
  // which error the reader reports first) must not depend on the block size.
  // Requests of at most kBuffer bytes make zlib decompress through its own
  // buffer, whose fills depend on the stream only (larger requests are
  // decompressed in place, and a failure loses the whole request).
  size_t Read(char* dst, size_t n) override {
    if (failed_) Corrupt();
    size_t got = 0;
    while (got < n) {
      const unsigned want = static_cast<unsigned>(std::min<size_t>(n - got, kBuffer));
      const z_off_t before = gztell(gz_);
      const int r = gzread(gz_, dst + got, want);
      if (r > 0) {
        got += static_cast<size_t>(r);
        continue;
      }
      int err = Z_OK;
      gzerror(gz_, &err);
      if (r < 0 || err != Z_OK) {
        // gzread returns -1 without counting the bytes it copied before the
        // failing inflate; its position does count them.
        const z_off_t after = gztell(gz_);
        if (r < 0 && before >= 0 && after > before) got += static_cast<size_t>(after - before);
        failed_ = true;
      }
      break;
    }
    consumed_.store(gzoffset(gz_), std::memory_order_relaxed);
    if (failed_ && got == 0) Corrupt();
    return got;
  }
  long long Consumed() const override { return consumed_.load(std::memory_order_relaxed); }
  bool ErrorPending() const override { return failed_; }

 private:
  [[noreturn]] void Corrupt() {
    int err = Z_OK;
    const char* msg = gzerror(gz_, &err);
    ThrowGzipDamage(path_, msg ? msg : "unknown zlib error");
  }
  static constexpr unsigned kBuffer = 1u << 20;  // zlib's buffer size (gzbuffer)
  std::string path_;
  gzFile gz_ = nullptr;
  bool failed_ = false;  // the stream failed after delivering data; next Read throws
  std::atomic<long long> consumed_{0};
};

#if defined(CHAMBERCAL_HAVE_ISAL)
// GzSource with ISA-L's inflate (igzip), which decompresses several times
// faster than zlib.
// The same stream semantics as zlib's gzread: members of a concatenated
// file follow each other, bytes after a member that do not start another one
// are ignored, and a damaged or truncated stream yields every byte
// decompressed before the damage, then the error on the next call. The
// output is decompressed in chunks of kOut bytes into a buffer of its own,
// from input read kIn bytes at a time, so where the data ends on damage
// depends on the stream only, not on the sizes the reader asks for.
class IsalGzSource : public ByteSource {
 public:
  IsalGzSource(int fd, std::string path)
      : fd_(fd), path_(std::move(path)), in_(new uint8_t[kIn]), out_(new uint8_t[kOut]) {
    isal_inflate_init(&state_);
    state_.crc_flag = ISAL_GZIP;
    state_.next_in = in_.get();
    state_.avail_in = 0;
  }
  ~IsalGzSource() override { ::close(fd_); }
  size_t Read(char* dst, size_t n) override {
    size_t got = 0;
    while (got < n) {
      if (out_pos_ < out_len_) {
        const size_t k = std::min(n - got, out_len_ - out_pos_);
        std::memcpy(dst + got, out_.get() + out_pos_, k);
        out_pos_ += k;
        got += k;
        continue;
      }
      if (end_ || !error_.empty()) break;
      Fill();
    }
    consumed_.store(read_ - state_.avail_in, std::memory_order_relaxed);
    if (got == 0 && !error_.empty()) Corrupt();
    return got;
  }
  long long Consumed() const override { return consumed_.load(std::memory_order_relaxed); }
  bool ErrorPending() const override { return !error_.empty(); }

 private:
  // Decompresses up to kOut bytes into out_.
  void Fill() {
    state_.next_out = out_.get();
    state_.avail_out = kOut;
    while (state_.avail_out > 0) {
      if (state_.block_state == ISAL_BLOCK_FINISH) {  // a member ended (its CRC checked)
        if (state_.avail_in < 2) Refill();
        if (state_.avail_in >= 2 && state_.next_in[0] == 0x1f && state_.next_in[1] == 0x8b) {
          uint8_t* const next_in = state_.next_in;
          const uint32_t avail_in = state_.avail_in;
          isal_inflate_reset(&state_);
          state_.crc_flag = ISAL_GZIP;
          state_.next_in = next_in;
          state_.avail_in = avail_in;
          continue;
        }
        end_ = true;  // the end, or trailing bytes that are not a member (ignored)
        break;
      }
      if (state_.avail_in == 0 && !Refill()) {
        error_ = "unexpected end of file";
        break;
      }
      const uint32_t in_before = state_.avail_in, out_before = state_.avail_out;
      const int r = isal_inflate(&state_);
      if (r >= 0 && state_.block_state != ISAL_BLOCK_FINISH && state_.avail_in == in_before &&
          state_.avail_out == out_before && !Refill()) {
        error_ = "unexpected end of file";  // no progress: it needs input there is not
        break;
      }
      if (r < 0) {
        error_ = r == ISAL_INCORRECT_CHECKSUM   ? "incorrect data check"
                 : r == ISAL_INVALID_WRAPPER    ? "incorrect header"
                 : r == ISAL_UNSUPPORTED_METHOD ? "unknown compression method"
                                                : "invalid compressed data";
        break;
      }
    }
    out_pos_ = 0;
    out_len_ = kOut - state_.avail_out;
  }
  // Moves the unread input to the buffer's start and reads up to kIn bytes
  // in all; false at the end of the file.
  bool Refill() {
    const uint32_t keep = state_.avail_in;
    if (keep > 0 && state_.next_in != in_.get()) std::memmove(in_.get(), state_.next_in, keep);
    const size_t got = ReadFull(fd_, path_, in_.get() + keep, kIn - keep);
    read_ += static_cast<long long>(got);
    const size_t have = keep + got;
    state_.next_in = in_.get();
    state_.avail_in = static_cast<uint32_t>(have);
    return got > 0;
  }
  [[noreturn]] void Corrupt() { ThrowGzipDamage(path_, error_); }
  static constexpr size_t kIn = 1u << 20, kOut = 1u << 20;
  int fd_;
  std::string path_;
  std::unique_ptr<uint8_t[]> in_, out_;
  inflate_state state_{};
  size_t out_pos_ = 0, out_len_ = 0;
  long long read_ = 0;  // compressed bytes read from the file
  bool end_ = false;
  std::string error_;  // set when the stream failed; thrown once its data is read
  std::atomic<long long> consumed_{0};
};
#endif

// Growable byte buffer that, unlike std::string::resize, does not clear
// what it exposes (the bytes are read into it right away).
class TextBuffer {
 public:
  TextBuffer() = default;
  TextBuffer(TextBuffer&& o) noexcept
      : mem_(std::move(o.mem_)), size_(std::exchange(o.size_, 0)), cap_(std::exchange(o.cap_, 0)) {}
  TextBuffer& operator=(TextBuffer&& o) noexcept {
    mem_ = std::move(o.mem_);
    size_ = std::exchange(o.size_, 0);
    cap_ = std::exchange(o.cap_, 0);
    return *this;
  }

  char* data() { return static_cast<char*>(mem_.data()); }
  size_t size() const { return size_; }
  void Clear() { size_ = 0; }
  void Reserve(size_t n) {
    if (n <= cap_) return;
    LargeBuffer mem(std::max(n, cap_ + cap_ / 2) + kParsePadding);
    if (size_ > 0) std::memcpy(mem.data(), mem_.data(), size_);
    mem_ = std::move(mem);
    cap_ = mem_.bytes() - kParsePadding;
  }
  void SetSize(size_t n) { size_ = n; }  // n <= capacity
  void Append(const char* p, size_t n) {
    Reserve(size_ + n);
    if (n > 0) std::memcpy(data() + size_, p, n);
    size_ += n;
  }
  void Assign(const char* p, size_t n) {
    Clear();
    Append(p, n);
  }
  // Drops the first n bytes (n <= size()).
  void EraseFront(size_t n) {
    if (n > 0) std::memmove(data(), data() + n, size_ - n);
    size_ -= n;
  }
  std::string_view view() const { return {static_cast<const char*>(mem_.data()), size_}; }

 private:
  LargeBuffer mem_;
  size_t size_ = 0, cap_ = 0;  // cap_: mem_ less the padding
};

// A block on its way through the pipeline.
struct Work {
  TextBuffer buf;
  RowBatch batch;
  uint32_t lines = 0;
  ParseError error;
  std::exception_ptr exception;  // failure while reading
  bool end = false;              // no more blocks
};

}  // namespace

// ------------------------------------------------------------ RowBuffer
void RowBuffer::reserve(size_t n) {
  if (n <= capacity_) return;
  LargeBuffer mem((n + kGroup - 1) / kGroup * kGroup * sizeof(LogRow));
  if (size_ > 0) std::memcpy(mem.data(), data_, size_ * sizeof(LogRow));
  mem_ = std::move(mem);
  data_ = static_cast<LogRow*>(mem_.data());
  capacity_ = mem_.bytes() / (kGroup * sizeof(LogRow)) * kGroup;
}

// ------------------------------------------------------------ implementation
struct LogReader::Impl {
  LogReaderOptions options;
  ParsePlan plan;
  std::string path;
  std::unique_ptr<ByteSource> source;
  TextBuffer carry;
  bool source_eof = false;
  long long next_seq_to_read = 0;

  // Consumer state.
  long long next_seq = 0;
  long long next_line = 1;
  std::unique_ptr<Work> current;
  std::exception_ptr pending;
  bool finished = false;

  // Threads.
  bool threaded = false;
  size_t max_in_flight = 4;
  std::thread reader;
  std::vector<std::thread> workers;
  std::mutex mu;
  std::condition_variable cv_read, cv_work, cv_done;
  std::deque<std::unique_ptr<Work>> to_parse;
  std::map<long long, std::unique_ptr<Work>> parsed;
  std::vector<std::unique_ptr<Work>> spare;
  size_t in_flight = 0;
  bool stop = false;
  // Plain files: no reader thread; the parse threads (the caller among
  // them) read the next block themselves, one at a time (`reading`), then
  // parse it, which saves the reader's wake-ups that preempt a parse thread.
  // gzip keeps the reader thread: decompressing takes longer than parsing,
  // and the parse threads would wait that long for their turn.
  bool self_read = false;
  bool reading = false;    // a thread is in ReadBlock
  bool read_done = false;  // the block with `end` (or an error) was read

  ~Impl() { StopThreads(); }

  // Stops the pipeline threads; blocks they hold are dropped.
  void StopThreads() {
    {
      std::lock_guard<std::mutex> lock(mu);
      stop = true;
    }
    cv_read.notify_all();
    cv_work.notify_all();
    cv_done.notify_all();
    if (reader.joinable()) reader.join();
    for (auto& w : workers) w.join();
    workers.clear();
  }

  // Reads the next block (cut at the last newline) into *w. Sets w->end at the
  // end of input. Throws on read failure.
  void ReadBlock(Work* w) {
    TextBuffer& buf = w->buf;
    const size_t want = options.block_bytes;
    buf.Clear();
    buf.Reserve(std::max(want, carry.size()));  // once, at the size of a block
    buf.Append(carry.data(), carry.size());
    carry.Clear();
    auto read_more = [&](size_t n) {
      buf.Reserve(buf.size() + n);
      const size_t got = source->Read(buf.data() + buf.size(), n);
      buf.SetSize(buf.size() + got);
      if (got < n && !source->ErrorPending()) source_eof = true;
    };
    // After a failure of the source, the lines carried over are parsed before
    // the next read throws the error (block size independent).
    const bool hold = source->ErrorPending() && buf.size() > 0;
    if (!source_eof && !hold && buf.size() < want) read_more(want - buf.size());
    while (true) {
      if (buf.size() == 0) {
        w->end = true;
        return;
      }
      const char* d = buf.data();
      const void* nl = ::memrchr(d, '\n', buf.size());
      if (nl != nullptr) {
        const size_t last = static_cast<size_t>(static_cast<const char*>(nl) - d);
        carry.Assign(d + last + 1, buf.size() - last - 1);
        buf.SetSize(last + 1);
        break;
      }
      if (source_eof) break;  // final line without a line break
      if (buf.size() > options.max_line_bytes) {
        buf.Clear();
        SetError(&w->error, 0, 1, BadLineReason::kLongLine,
                 "line is longer than " + std::to_string(options.max_line_bytes) + " bytes",
                 "this is not a line-oriented text log (binary data or missing line breaks)");
        source_eof = true;
        break;
      }
      read_more(want);  // a line longer than the block: read on
    }
    // The fast path needs non-digit bytes after the text.
    if (buf.data() != nullptr) std::memset(buf.data() + buf.size(), 0, kParsePadding);
    w->batch.text = buf.view();
  }

  void Parse(Work* w) {
    if (w->end || w->error.set) return;
    // Room for rows of 32 bytes on average (a chambercal log has about 44):
    // the rows take twice the text, and what is reserved shares the heap's
    // pages, so it costs memory. A block of shorter rows grows its buffer
    // once, which it keeps for the blocks after.
    w->batch.rows.reserve(w->batch.text.size() / 32 + 16);
    ParseBlock(plan, w->batch.text, &w->batch, &w->lines, &w->error);
  }

  // Read on a pipeline thread (or the caller's single thread): a read
  // failure ends the input there and travels with the block to the
  // consumer, which throws it in file order.
  void ReadBlockKeepingException(Work* w) {
    try {
      ReadBlock(w);
    } catch (...) {
      w->exception = std::current_exception();
      w->end = true;
    }
  }

  // Parse on a pipeline thread: a failure travels with the block to the
  // consumer, which throws it in file order.
  void ParseKeepingException(Work* w) {
    try {
      Parse(w);
    } catch (...) {
      w->exception = std::current_exception();
    }
  }

  std::unique_ptr<Work> TakeSpare() {
    if (!spare.empty()) {
      auto w = std::move(spare.back());
      spare.pop_back();
      w->batch.rows.clear();
      w->batch.skipped.clear();
      w->batch.text = {};
      w->buf.Clear();
      w->lines = 0;
      w->error = ParseError{};
      w->exception = nullptr;
      w->end = false;
      return w;
    }
    return std::make_unique<Work>();
  }

  void ReaderLoop() {
    while (true) {
      std::unique_ptr<Work> w;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv_read.wait(lock, [&] { return stop || in_flight < max_in_flight; });
        if (stop) return;
        ++in_flight;
        w = TakeSpare();
      }
      w->batch.seq = next_seq_to_read++;
      ReadBlockKeepingException(w.get());
      const bool last = w->end || w->error.set;
      {
        std::lock_guard<std::mutex> lock(mu);
        if (last) {
          parsed[w->batch.seq] = std::move(w);
          cv_done.notify_all();
        } else {
          to_parse.push_back(std::move(w));
          cv_work.notify_one();
        }
      }
      if (last) return;
    }
  }

  void WorkerLoop() {
    while (true) {
      std::unique_ptr<Work> w;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv_work.wait(lock, [&] { return stop || !to_parse.empty(); });
        if (stop) return;
        w = std::move(to_parse.front());
        to_parse.pop_front();
      }
      ParseKeepingException(w.get());
      {
        std::lock_guard<std::mutex> lock(mu);
        parsed[w->batch.seq] = std::move(w);
      }
      cv_done.notify_all();
    }
  }

  // Self-read: takes the reading turn and a free block when both are
  // available (false: reading is over, or stop). Call with `lock` held.
  bool TakeReadTurn(std::unique_lock<std::mutex>& lock, bool wait, std::unique_ptr<Work>* w) {
    const auto ready = [&] { return stop || read_done || (!reading && in_flight < max_in_flight); };
    if (wait) {
      cv_read.wait(lock, ready);
    } else if (!ready()) {
      return false;
    }
    if (stop || read_done) return false;
    reading = true;
    ++in_flight;
    *w = TakeSpare();
    (*w)->batch.seq = next_seq_to_read++;
    return true;
  }
  // Self-read: reads the block of the turn taken, hands the turn on, and
  // parses the block (or queues the end). Call without the lock.
  void ReadThenParse(std::unique_ptr<Work> w) {
    ReadBlockKeepingException(w.get());
    const bool last = w->end || w->error.set;
    {
      std::lock_guard<std::mutex> lock(mu);
      reading = false;
      if (last) {
        read_done = true;
        parsed[w->batch.seq] = std::move(w);
      }
    }
    cv_read.notify_all();
    if (last) {
      cv_done.notify_all();
      return;
    }
    ParseKeepingException(w.get());
    {
      std::lock_guard<std::mutex> lock(mu);
      parsed[w->batch.seq] = std::move(w);
    }
    cv_done.notify_all();
  }

  void SelfReadWorkerLoop() {
    while (true) {
      std::unique_ptr<Work> w;
      {
        std::unique_lock<std::mutex> lock(mu);
        if (!TakeReadTurn(lock, true, &w)) return;
      }
      ReadThenParse(std::move(w));
    }
  }

  void Start(int threads) {
    threaded = threads > 1;
    if (!threaded) return;
    plan.stream_rows = true;
    max_in_flight = static_cast<size_t>(threads + 2);
    if (self_read) {
      for (int i = 1; i < threads; ++i) workers.emplace_back([this] { SelfReadWorkerLoop(); });
      return;
    }
    reader = std::thread([this] { ReaderLoop(); });
    // The calling thread is one of the parse threads: it parses blocks while
    // the one it needs next is not ready, so threads - 1 workers suffice
    // (another would only preempt the caller, whose row processing is the
    // critical path).
    for (int i = 1; i < threads; ++i) workers.emplace_back([this] { WorkerLoop(); });
  }

  std::unique_ptr<Work> NextWork() {
    if (!threaded) {
      auto w = TakeSpare();
      w->batch.seq = next_seq_to_read++;
      ReadBlockKeepingException(w.get());
      Parse(w.get());
      return w;
    }
    std::unique_lock<std::mutex> lock(mu);
    while (parsed.count(next_seq) == 0) {
      std::unique_ptr<Work> turn;
      if (self_read && TakeReadTurn(lock, false, &turn)) {  // read and parse one while waiting
        lock.unlock();
        ReadThenParse(std::move(turn));
        lock.lock();
        continue;
      }
      if (!to_parse.empty()) {  // parse one while waiting
        auto w = std::move(to_parse.front());
        to_parse.pop_front();
        lock.unlock();
        ParseKeepingException(w.get());
        lock.lock();
        const long long seq = w->batch.seq;
        parsed[seq] = std::move(w);
        continue;
      }
      cv_done.wait(lock);
    }
    auto it = parsed.find(next_seq);
    auto w = std::move(it->second);
    parsed.erase(it);
    return w;
  }

  void Recycle(std::unique_ptr<Work> w) {
    if (!w) return;
    if (!threaded) {
      spare.push_back(std::move(w));
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      spare.push_back(std::move(w));
      --in_flight;
    }
    cv_read.notify_one();
  }
};

namespace {

std::unique_ptr<ByteSource> OpenSource(const std::string& path, TextBuffer* first,
                                       size_t first_bytes, bool use_isal, bool* gzip,
                                       long long* file_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    ThrowIo(path, std::string("cannot open log: ") + std::strerror(errno),
            "check the path and permissions");
  }
  struct stat st {};
  if (::fstat(fd, &st) == 0) {
    if (S_ISDIR(st.st_mode)) {
      ::close(fd);
      ThrowIo(path, "is a folder, not a log file", "pass the log files inside it");
    }
    *file_bytes = static_cast<long long>(st.st_size);
  }
#ifdef POSIX_FADV_SEQUENTIAL
  ::posix_fadvise(fd, 0, 0, POSIX_FADV_SEQUENTIAL);
#endif
  auto plain = std::make_unique<FdSource>(fd, path);
  first->Reserve(first_bytes);
  first->SetSize(plain->Read(first->data(), first_bytes));
  const auto byte = [&](size_t i) {
    return i < first->size() ? static_cast<unsigned char>(first->data()[i]) : 0u;
  };
  *gzip = byte(0) == 0x1f && byte(1) == 0x8b;
  if (*gzip) {
    const int fd2 = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd2 < 0) ThrowIo(path, std::string("cannot reopen log: ") + std::strerror(errno));
    plain.reset();
    std::unique_ptr<ByteSource> gz;
#if defined(CHAMBERCAL_HAVE_ISAL)
    if (use_isal) gz = std::make_unique<IsalGzSource>(fd2, path);
#else
    (void)use_isal;
#endif
    if (!gz) gz = std::make_unique<GzSource>(fd2, path);
    first->SetSize(gz->Read(first->data(), first_bytes));
    return gz;
  }
  const char* other = nullptr;
  if (byte(0) == 0x28 && byte(1) == 0xb5 && byte(2) == 0x2f && byte(3) == 0xfd) other = "zstd";
  if (byte(0) == 0xfd && byte(1) == '7' && byte(2) == 'z' && byte(3) == 'X') other = "xz";
  if (byte(0) == 'B' && byte(1) == 'Z' && byte(2) == 'h') other = "bzip2";
  if (byte(0) == 'P' && byte(1) == 'K' && byte(2) == 3 && byte(3) == 4) other = "zip";
  if (other != nullptr) {
    ThrowInput({path, 0, 0}, std::string("log is compressed with ") + other + ", which is not read",
               "decompress it first, or recompress it with gzip (read directly)");
  }
  return plain;
}

bool ParseMetadataLine(std::string_view line, std::string* key, std::string* value) {
  // "# key: value"
  line.remove_prefix(1);
  const size_t colon = line.find(':');
  if (colon == std::string_view::npos) return false;
  const std::string_view k = Trim(line.substr(0, colon));
  if (k.empty()) return false;
  for (char c : k) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) {
      return false;
    }
  }
  *key = std::string(k);
  *value = std::string(Trim(line.substr(colon + 1)));
  return true;
}

// A header name in double quotes, as spreadsheet and data-logger exports
// write them ("t","temp_c",...), is the name without them ("" inside is ").
std::string Unquote(std::string_view name) {
  if (name.size() < 2 || name.front() != '"' || name.back() != '"') return std::string(name);
  std::string out;
  for (size_t i = 1; i + 1 < name.size(); ++i) {
    out += name[i];
    if (name[i] == '"' && name[i + 1] == '"') ++i;
  }
  return out;
}

std::vector<std::string> SplitHeader(std::string_view line, char delim) {
  std::vector<std::string> out;
  if (delim == 0) {
    size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && IsBlank(line[i])) ++i;
      if (i >= line.size()) break;
      const size_t s = i;
      while (i < line.size() && !IsBlank(line[i])) ++i;
      out.push_back(Unquote(line.substr(s, i - s)));
    }
    return out;
  }
  for (std::string_view f : SplitFields(line, delim)) out.push_back(Unquote(Trim(f)));
  return out;
}


// The error of a line longer than the reader accepts.
[[noreturn]] void ThrowLongLine(const std::string& path, long long line, size_t max_line_bytes) {
  ThrowInput({path, line, 1}, "line is longer than " + std::to_string(max_line_bytes) + " bytes",
             "this is not a line-oriented text log (binary data or missing line breaks)");
}

// Where the lines before the data end: `pos` is the byte after them in the
// text read so far, `line_no` the last line's number, `header_line` the
// header row (or the first data row of a headerless layout; empty when the
// file has neither).
struct HeaderScan {
  size_t pos = 0;
  long long line_no = 0;
  std::string_view header_line;
};

// Reads the metadata ("# key: value") and comment lines and the blank lines
// before the header row into header->metadata, reading more of the source
// into *text while no line break ends the line. Throws for a line that is
// too long or holds binary data.
HeaderScan ScanToHeader(LogReader::Impl& im, TextBuffer* text, LogHeader* header) {
  const LogReaderOptions& options = im.options;
  HeaderScan scan;
  if (text->size() >= 3 && StripBom(text->view()).size() == text->size() - 3) scan.pos = 3;
  while (true) {
    size_t nl = text->view().find('\n', scan.pos);
    if (nl == std::string::npos && !im.source_eof) {
      if (text->size() - scan.pos > options.max_line_bytes) {
        ThrowLongLine(im.path, scan.line_no + 1, options.max_line_bytes);
      }
      const size_t old = text->size();
      text->Reserve(old + options.block_bytes);
      const size_t got = im.source->Read(text->data() + old, options.block_bytes);
      text->SetSize(old + got);
      if (got < options.block_bytes && !im.source->ErrorPending()) im.source_eof = true;
      continue;
    }
    if (nl == std::string::npos) nl = text->size();
    if (scan.pos >= text->size()) return scan;
    ++scan.line_no;
    const std::string_view raw(text->data() + scan.pos, nl - scan.pos);
    if (raw.size() > options.max_line_bytes) {
      ThrowLongLine(im.path, scan.line_no, options.max_line_bytes);
    }
    unsigned char bad = 0;
    if (HasBinaryByte(raw, &bad)) {
      const size_t at = raw.find(static_cast<char>(bad));
      char buf[8];
      std::snprintf(buf, sizeof(buf), "0x%02x", bad);
      ThrowInput({im.path, scan.line_no, static_cast<int>(at) + 1},
                 std::string("binary data (byte ") + buf + "): not a text log",
                 "pass a CSV/text log (gzip-compressed is fine)");
    }
    const std::string_view line = Trim(raw);
    if (!line.empty() && line.front() != '#') {
      scan.header_line = line;
      if (options.mapping.header) {
        header->header_line = scan.line_no;
        scan.pos = nl + 1;
      } else {
        --scan.line_no;  // the data starts here
      }
      return scan;
    }
    std::string k, v;
    if (!line.empty() && ParseMetadataLine(line, &k, &v)) header->metadata.emplace(k, v);
    scan.pos = nl + 1;
  }
}

// The column names of the header row ("#1", "#2", ... without a header).
// Throws for an unnamed column or a name given twice.
std::vector<std::string> ColumnNames(const ParsePlan& plan, const ColumnMapping& map,
                                     const std::string& path, const HeaderScan& scan) {
  std::vector<std::string> names = SplitHeader(scan.header_line, plan.delim);
  if (!map.header) {
    for (size_t i = 0; i < names.size(); ++i) names[i] = "#" + std::to_string(i + 1);
    return names;
  }
  for (size_t i = 0; i < names.size(); ++i) {
    const auto column = [&] { return ColumnOffset(plan, scan.header_line, static_cast<int>(i)); };
    if (names[i].empty()) {
      ThrowInput({path, scan.line_no, column()},
                 "header column " + std::to_string(i + 1) + " has no name",
                 "name every column, e.g. t,temp_c,ax,ay,az,gx,gy,gz,pose");
    }
    for (size_t j = 0; j < i; ++j) {
      if (names[j] == names[i]) {
        ThrowInput({path, scan.line_no, column()}, "header names column '" + names[i] + "' twice",
                   "give every column its own name");
      }
    }
  }
  return names;
}

// The 0-based column of `field` by the mapping (-1: absent). Throws for a
// bad or missing source.
int SourceColumn(const ColumnMapping& map, Field field, const std::vector<std::string>& names,
                 const std::string& path, long long line_no) {
  const std::string& src = map.source[static_cast<int>(field)];
  if (src == "-") return -1;
  if (!src.empty() && src[0] == '#') {
    long long n = 0;
    if (!ParseInt(std::string_view(src).substr(1), &n) || n < 1) {
      throw Error(ErrorKind::kUsage,
                  "column index '" + src + "' for " + FieldName(field) + " is not #N (N >= 1)",
                  "give columns as #1, #2, ...");
    }
    if (n > static_cast<long long>(names.size())) {
      ThrowInput({path, line_no + (map.header ? 0 : 1), 0},
                 std::string("column ") + src + " for '" + FieldName(field) +
                     "' does not exist: the file has " + std::to_string(names.size()) + " columns",
                 "check the column mapping");
    }
    return static_cast<int>(n - 1);
  }
  if (!map.header) {
    if (!src.empty()) {
      throw Error(ErrorKind::kUsage,
                  std::string("column '") + src + "' for " + FieldName(field) +
                      " is a name, but the layout has no header",
                  "give columns as #N for a headerless layout");
    }
    return -1;  // headerless default: absent
  }
  const std::string want = src.empty() ? FieldName(field) : src;
  const auto it = std::find(names.begin(), names.end(), want);
  if (it != names.end()) return static_cast<int>(it - names.begin());
  const bool optional_field = field == Field::kPose || field == Field::kChamberC ||
                              (field == Field::kT && map.rate_hz > 0);
  if (src.empty() && optional_field) return -1;
  std::string all;
  for (const auto& n : names) all += (all.empty() ? "" : ",") + n;
  ThrowInput({path, line_no, 1},
             std::string("missing required column '") + want + "'" +
                 (src.empty() ? "" : std::string(" (for ") + FieldName(field) + ")") +
                 "; the header has: " + all,
             src.empty() && field == Field::kT
                 ? "add the time column, or give --rate-hz for a log without time"
                 : "rename the column in the header, or map it with --column " +
                       std::string(FieldName(field)) + "=NAME (or =- when absent)");
}

// Maps every field to its column: plan->col_field and header->column_of.
// Throws when two fields share a column.
void MapFields(const ColumnMapping& map, const std::string& path, long long line_no,
               ParsePlan* plan, LogHeader* header) {
  const std::vector<std::string>& names = header->columns;
  plan->col_field.assign(names.size(), -1);
  for (int f = 0; f < kNumFields; ++f) {
    const Field field = FieldAt(f);
    const int col = SourceColumn(map, field, names, path, line_no);
    if (col >= 0) {
      if (plan->col_field[col] >= 0) {
        throw Error(ErrorKind::kUsage,
                    std::string("column '") + names[col] + "' is mapped to both " +
                        FieldName(FieldAt(plan->col_field[col])) + " and " + FieldName(field),
                    "map every field to its own column");
      }
      plan->col_field[col] = static_cast<int8_t>(f);
    }
    header->column_of[f] = col;
  }
}

}  // namespace

LogReader::LogReader(const std::string& path, const LogReaderOptions& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& im = *impl_;
  im.options = options;
  im.path = path;
  header_.path = path;
  if (options.block_bytes < 4096) {
    throw Error(ErrorKind::kUsage, "block size below 4096 bytes", "use a larger block size");
  }
  if (IsUlogFile(path)) {
    binary_ = std::make_unique<UlogRows>(path, options, &header_);
    return;
  }
  if (IsDataflashFile(path)) {
    binary_ = std::make_unique<DataflashRows>(path, options, &header_);
    return;
  }
  TextBuffer text;
  im.source = OpenSource(path, &text, options.block_bytes, options.use_isal, &header_.gzip,
                         &header_.file_bytes);
  if (text.size() < options.block_bytes && !im.source->ErrorPending()) im.source_eof = true;
  if (text.size() == 0) {
    ThrowInput({path, 0, 0}, "log file is empty", "the logger wrote nothing; check the recording");
  }
  const ColumnMapping& map = options.mapping;
  im.plan.delim = map.delimiter == ' ' ? 0 : map.delimiter;
  im.plan.time_scale = map.time_scale;
  im.plan.max_line = options.max_line_bytes;
  im.plan.skip_bad_lines = options.bad_lines == BadLines::kSkip;
  im.plan.path = options.portable_parser ? ParsePath::kPortable : WidestParsePath();

  const HeaderScan scan = ScanToHeader(im, &text, &header_);
  if (scan.header_line.empty()) {
    ThrowInput({path, scan.line_no, 0},
               map.header ? "log has no header row (only metadata, comments or blank lines)"
                          : "log has no data rows",
               map.header ? "the first line that is not a '# key: value' line must be the "
                            "header t,temp_c,ax,ay,az,gx,gy,gz[,pose][,chamber_c]"
                          : "check that this is the right file");
  }
  header_.columns = ColumnNames(im.plan, map, path, scan);
  im.plan.ncols = static_cast<int>(header_.columns.size());
  im.plan.col_name = header_.columns;
  MapFields(map, path, scan.line_no, &im.plan, &header_);
  SetUpFastPaths(&im.plan);
  if (!header_.Has(Field::kT) && !(map.rate_hz > 0)) {
    throw Error(ErrorKind::kUsage, std::string("no time column mapped in ") + path,
                "map the time column, or give a sample rate for a log without time");
  }

  // The rest of what was read is the start of the first block.
  im.next_line = scan.line_no + 1;
  text.EraseFront(std::min(scan.pos, text.size()));
  im.carry = std::move(text);
  int threads = options.threads;
  if (threads <= 0) {
    threads = static_cast<int>(std::min(4u, std::max(1u, std::thread::hardware_concurrency())));
  }
  // Small files: a single thread is fastest and avoids thread start-up.
  if (im.source_eof && im.carry.size() < options.block_bytes) threads = 1;
  im.self_read = !header_.gzip;
  im.Start(threads);
}

LogReader::~LogReader() = default;

long long LogReader::BytesConsumed() const {
  return binary_ ? binary_->BytesConsumed() : impl_->source->Consumed();
}

SourceLocation LogReader::Where(const RowBatch& batch, const LogRow& row, Field field) const {
  if (binary_) return {header_.path, 0, 0};
  const Impl& im = *impl_;
  std::string_view line = batch.text.substr(row.offset);
  const size_t nl = line.find('\n');
  if (nl != std::string_view::npos) line = line.substr(0, nl);
  int column = 0;
  const int col = header_.column_of[static_cast<int>(field)];
  if (col >= 0) column = ColumnOffset(im.plan, line, col);
  return {header_.path, batch.first_line + row.line_in_block, column};
}

void LogReader::ThrowAt(const RowBatch& batch, const LogRow& row, Field field,
                        const std::string& message, const std::string& hint) const {
  throw DamageOr(
      Error(ErrorKind::kInput, message + ByteOffsetText(row), hint, Where(batch, row, field)));
}

std::string LogReader::ByteOffsetText(const LogRow& row) const {
  return binary_ ? " at byte offset " + std::to_string(binary_->OffsetOf(row)) : std::string();
}

void LogReader::ThrowError(Error e) const { throw DamageOr(std::move(e)); }

// Deflate has no check until the end of a member: a damaged stream may
// decompress to wrong bytes for a while before an invalid code or the CRC
// shows the damage, and those bytes then fail as a bad line (or a time that
// goes back). Reporting that line would send the user to fix the data; the
// file is what needs replacing. Only error paths pay for reading on.
Error LogReader::DamageOr(Error e) const {
  Impl& im = *impl_;
  if (!header_.gzip) return e;
  im.StopThreads();
  try {
    std::vector<char> buf(1u << 20);
    while (im.source->Read(buf.data(), buf.size()) > 0) {
    }
  } catch (const Error& damage) {
    if (damage.kind() != ErrorKind::kInput) throw;
    return Error(ErrorKind::kInput,
                 damage.message() + "; the text before the damage may be garbled too (line " +
                     std::to_string(e.where().line) + ": " + e.message() + ")",
                 damage.hint(), damage.where());
  }
  return e;
}

// t = (sample index from 0) / rate: a skipped line was a sample too (its
// values unreadable), so the rows after it keep their times.
void LogReader::TimeFromRate(double rate, RowBatch* batch) const {
  long long i = rows_returned_ + samples_skipped_;
  size_t k = 0;
  const std::vector<SkippedLine>& skipped = batch->skipped;
  for (size_t r = 0; r < batch->rows.size(); ++r) {
    for (; k < skipped.size() && skipped[k].rows_before <= r; ++k) ++i;
    batch->rows[r].t = static_cast<double>(i++) / rate;
  }
}

const RowBatch* LogReader::Next() {
  if (binary_) return binary_->Next();
  Impl& im = *impl_;
  if (im.pending) std::rethrow_exception(im.pending);
  if (im.current) im.Recycle(std::move(im.current));
  if (im.finished) return nullptr;
  std::unique_ptr<Work> w = im.NextWork();
  ++im.next_seq;
  if (w->exception) {
    im.finished = true;
    im.pending = w->exception;
    std::rethrow_exception(w->exception);
  }
  w->batch.first_line = im.next_line;
  im.next_line += w->lines;
  if (w->error.set) {
    im.finished = true;
    const ParseError& e = w->error;
    im.pending = std::make_exception_ptr(
        DamageOr(Error(ErrorKind::kInput, e.message, e.hint,
                       SourceLocation{header_.path, w->batch.first_line + e.line, e.column})));
    if (w->batch.rows.empty()) std::rethrow_exception(im.pending);
  } else if (w->end) {
    im.finished = true;
    im.Recycle(std::move(w));
    if (rows_returned_ == 0) {
      ThrowInput(
          {header_.path, im.next_line - 1, 0},
          header_.header_line > 0 ? "log has a header but no data rows" : "log has no data rows",
          "the recording stopped before the first sample; check the logger");
    }
    return nullptr;
  }
  const double rate = im.options.mapping.rate_hz;
  if (!header_.Has(Field::kT) && rate > 0) TimeFromRate(rate, &w->batch);
  rows_returned_ += static_cast<long long>(w->batch.rows.size());
  samples_skipped_ += static_cast<long long>(w->batch.skipped.size());
  im.current = std::move(w);
  return &im.current->batch;
}

}  // namespace chambercal::ingest
