#include "ingest/large_buffer.h"

#include <cstdint>
#include <cstring>
#include <new>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace chambercal::ingest {
namespace {
constexpr size_t kHugePage = size_t{2} << 20;
constexpr std::align_val_t kAlign{64};

// Whether an allocation of this size and kind is a mapping of its own.
bool Maps(size_t bytes, bool sparse) {
  return kLargeBufferMaps && bytes >= (sparse ? kLargeBufferSparseMinBytes : kLargeBufferMinBytes);
}

#if defined(__linux__)
// n bytes (whole huge pages) on a 2 MiB boundary: one huge page more is
// mapped and the unaligned ends are unmapped.
void* Map(size_t n, bool huge_pages) {
  void* raw =
      mmap(nullptr, n + kHugePage, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (raw == MAP_FAILED) throw std::bad_alloc();
  const auto start = reinterpret_cast<uintptr_t>(raw);
  const uintptr_t aligned = (start + kHugePage - 1) / kHugePage * kHugePage;
  if (aligned > start) munmap(raw, aligned - start);
  const uintptr_t tail = start + kHugePage - aligned;  // after aligned + n
  if (tail > 0) munmap(reinterpret_cast<void*>(aligned + n), tail);
  void* p = reinterpret_cast<void*>(aligned);
  // Advice only: without huge pages the mapping works with small ones.
  if (huge_pages) madvise(p, n, MADV_HUGEPAGE);
  return p;
}
void Unmap(void* p, size_t n) { munmap(p, n); }
#else
// Not reached: Maps() is false without Linux.
void* Map(size_t, bool) { throw std::bad_alloc(); }
void Unmap(void*, size_t) {}
#endif

}  // namespace

LargeBuffer::LargeBuffer(size_t min_bytes, Init init) {
  if (Maps(min_bytes, init == kZeroedSparse)) {
    bytes_ = (min_bytes + kHugePage - 1) / kHugePage * kHugePage;
    data_ = Map(bytes_, init != kZeroedSparse);  // a fresh mapping reads as zeros
    mapped_ = true;
    return;
  }
  bytes_ = min_bytes;
  data_ = ::operator new(min_bytes, kAlign);
  if (init != kUninitialized) std::memset(data_, 0, min_bytes);
}

void LargeBuffer::Free() {
  if (data_ == nullptr) return;
  if (mapped_) {
    Unmap(data_, bytes_);
  } else {
    ::operator delete(data_, kAlign);
  }
  data_ = nullptr;
}

}  // namespace chambercal::ingest
