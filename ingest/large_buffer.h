// Storage for ingest's large buffers: block text, parsed rows, the points of
// an Allan curve and its prefix sums, histograms.
//
// On virtual machines a page fault can cost as much as parsing a few hundred
// rows, and a 2 MiB huge page far more when the host has taken the memory
// back (after a few seconds idle, or after another process's small pages)
// than when it was in use shortly before. So what counts is how much memory a stage
// touches for the first time, and huge pages help only when they are filled.
// On Linux an allocation of kLargeBufferMinBytes or more is mapped on its
// own, 2 MiB aligned and rounded up to whole 2 MiB pages, and marked for
// transparent huge pages (madvise MADV_HUGEPAGE, which the kernel honours in
// its default "madvise" mode): the first touch of each 2 MiB takes one page
// fault instead of 512. Smaller allocations come from aligned operator new,
// so that several share the heap's pages, except sparse zeroed ones, mapped
// on small pages from kLargeBufferSparseMinBytes on. Other systems and
// AddressSanitizer builds (which must see the exact size to catch overruns)
// always use aligned operator new.
#pragma once

#include <cstddef>

namespace chambercal::ingest {

#if defined(__linux__) && !defined(__SANITIZE_ADDRESS__)
inline constexpr bool kLargeBufferMaps = true;
#else
inline constexpr bool kLargeBufferMaps = false;
#endif

// From this size on an allocation gets its own huge-page mapping. Below, a
// mapping of its own would fault in a whole huge page for less.
inline constexpr size_t kLargeBufferMinBytes = size_t{2} << 20;
// From this size on a kZeroedSparse allocation gets a mapping of its own on
// small pages, of which only those touched cost memory.
inline constexpr size_t kLargeBufferSparseMinBytes = size_t{256} << 10;

// One such allocation, 64-byte aligned, move-only.
class LargeBuffer {
 public:
  LargeBuffer() = default;
  enum Init {
    kUninitialized,
    kZeroed,  // all bytes() read as 0 (a fresh mapping does, untouched)
    // Zeros for memory used here and there (a histogram): a mapping without
    // the huge-page advice, whose untouched 4 KiB pages cost nothing.
    kZeroedSparse,
  };
  // At least min_bytes; bytes() tells how many (rounded up to whole 2 MiB
  // for a mapping). Throws std::bad_alloc.
  explicit LargeBuffer(size_t min_bytes, Init init = kUninitialized);
  ~LargeBuffer() { Free(); }
  LargeBuffer(LargeBuffer&& o) noexcept : data_(o.data_), bytes_(o.bytes_), mapped_(o.mapped_) {
    o.data_ = nullptr;
    o.bytes_ = 0;
  }
  LargeBuffer& operator=(LargeBuffer&& o) noexcept {
    if (this != &o) {
      Free();
      data_ = o.data_;
      bytes_ = o.bytes_;
      mapped_ = o.mapped_;
      o.data_ = nullptr;
      o.bytes_ = 0;
    }
    return *this;
  }
  LargeBuffer(const LargeBuffer&) = delete;
  LargeBuffer& operator=(const LargeBuffer&) = delete;

  void* data() const { return data_; }
  size_t bytes() const { return bytes_; }

 private:
  void Free();
  void* data_ = nullptr;
  size_t bytes_ = 0;
  bool mapped_ = false;  // a mapping of its own (else from operator new)
};

}  // namespace chambercal::ingest
