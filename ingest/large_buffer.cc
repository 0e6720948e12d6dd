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
}  // namespace

LargeBuffer::LargeBuffer(size_t min_bytes, Init init) : bytes_(min_bytes) {
#if defined(__linux__)
  if (kLargeBufferMaps && min_bytes >= kLargeBufferMinBytes) {
    const size_t n = (min_bytes + kHugePage - 1) / kHugePage * kHugePage;
    // Map one huge page more than needed and unmap the unaligned ends.
    void* raw =
        mmap(nullptr, n + kHugePage, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (raw == MAP_FAILED) throw std::bad_alloc();
    const auto start = reinterpret_cast<uintptr_t>(raw);
    const uintptr_t aligned = (start + kHugePage - 1) / kHugePage * kHugePage;
    if (aligned > start) munmap(raw, aligned - start);
    const uintptr_t tail = start + kHugePage - aligned;  // after aligned + n
    if (tail > 0) munmap(reinterpret_cast<void*>(aligned + n), tail);
    data_ = reinterpret_cast<void*>(aligned);
    bytes_ = n;
    // Advice only: without huge pages the mapping works with small ones.
    if (init != kZeroedSparse) madvise(data_, n, MADV_HUGEPAGE);
    return;
  }
#endif
  data_ = ::operator new(min_bytes, kAlign);
  if (init != kUninitialized) std::memset(data_, 0, min_bytes);
}

void LargeBuffer::Free() {
  if (data_ == nullptr) return;
#if defined(__linux__)
  if (kLargeBufferMaps && bytes_ >= kLargeBufferMinBytes) {
    munmap(data_, bytes_);
    data_ = nullptr;
    return;
  }
#endif
  ::operator delete(data_, kAlign);
  data_ = nullptr;
}

}  // namespace chambercal::ingest
