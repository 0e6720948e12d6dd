#include "ingest/large_buffer.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <utility>

namespace chambercal::ingest {
namespace {

bool AllZero(const LargeBuffer& b) {
  const auto* p = static_cast<const unsigned char*>(b.data());
  for (size_t i = 0; i < b.bytes(); ++i) {
    if (p[i] != 0) return false;
  }
  return true;
}

TEST(LargeBuffer, SmallAllocationIsAlignedAndExact) {
  LargeBuffer b(1000);
  ASSERT_NE(b.data(), nullptr);
  EXPECT_EQ(b.bytes(), 1000u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(b.data()) % 64, 0u);
  std::memset(b.data(), 0xAB, b.bytes());  // every byte is usable (ASan checks)
}

TEST(LargeBuffer, LargeAllocationCoversTheRequestAndIsAligned) {
  for (size_t want : {kLargeBufferMinBytes, kLargeBufferMinBytes + 1, size_t{5} << 20}) {
    LargeBuffer b(want);
    ASSERT_NE(b.data(), nullptr);
    EXPECT_GE(b.bytes(), want);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(b.data()) % 64, 0u);
    std::memset(b.data(), 0xCD, b.bytes());
    if (!kLargeBufferMaps) continue;
    // Whole, aligned huge pages, so that the kernel can back them as such.
    EXPECT_EQ(b.bytes() % (size_t{2} << 20), 0u) << want;
    EXPECT_EQ(reinterpret_cast<uintptr_t>(b.data()) % (size_t{2} << 20), 0u) << want;
  }
}

// Below kLargeBufferMinBytes a buffer shares the heap's pages (its size is
// exact), except a sparse zeroed one from kLargeBufferSparseMinBytes on, which
// is a mapping (whole 2 MiB, aligned).
TEST(LargeBuffer, OnlyLargeOrSparseBuffersAreMappings) {
  const size_t want = kLargeBufferSparseMinBytes + 4096;
  ASSERT_LT(want, kLargeBufferMinBytes);
  LargeBuffer dense(want), zeroed(want, LargeBuffer::kZeroed);
  EXPECT_EQ(dense.bytes(), want);
  EXPECT_EQ(zeroed.bytes(), want);
  LargeBuffer sparse(want, LargeBuffer::kZeroedSparse);
  std::memset(sparse.data(), 0x11, want);
  if (!kLargeBufferMaps) {
    EXPECT_EQ(sparse.bytes(), want);
    return;
  }
  EXPECT_EQ(sparse.bytes(), size_t{2} << 20);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(sparse.data()) % (size_t{2} << 20), 0u);
  // A mapping and a heap block keep their kind through moves (freed as such).
  LargeBuffer moved(std::move(sparse));
  dense = std::move(moved);
  EXPECT_EQ(dense.bytes(), size_t{2} << 20);
  moved = LargeBuffer(want);
  EXPECT_EQ(moved.bytes(), want);
}

TEST(LargeBuffer, ZeroedReadsAsZerosAtEverySize) {
  // The sizes straddle the mapping threshold, so both ways are tested; the
  // small one reuses memory a non-zero buffer of its size just freed.
  for (size_t want : {size_t{4096}, kLargeBufferSparseMinBytes - 64, kLargeBufferSparseMinBytes,
                      kLargeBufferMinBytes - 64, kLargeBufferMinBytes, size_t{3} << 20}) {
    {
      LargeBuffer dirty(want);
      std::memset(dirty.data(), 0x5A, dirty.bytes());
    }
    for (LargeBuffer::Init init : {LargeBuffer::kZeroed, LargeBuffer::kZeroedSparse}) {
      LargeBuffer b(want, init);
      EXPECT_TRUE(AllZero(b)) << want << " " << init;
    }
  }
}

TEST(LargeBuffer, MoveTransfersOwnership) {
  LargeBuffer a(kLargeBufferMinBytes);
  void* p = a.data();
  const size_t n = a.bytes();
  LargeBuffer b(std::move(a));
  EXPECT_EQ(b.data(), p);
  EXPECT_EQ(b.bytes(), n);
  EXPECT_EQ(a.data(), nullptr);  // NOLINT(bugprone-use-after-move): the moved-from state
  EXPECT_EQ(a.bytes(), 0u);
  LargeBuffer c(100);
  c = std::move(b);
  EXPECT_EQ(c.data(), p);
  EXPECT_EQ(b.data(), nullptr);  // NOLINT(bugprone-use-after-move)
  LargeBuffer empty;
  EXPECT_EQ(empty.data(), nullptr);
  EXPECT_EQ(empty.bytes(), 0u);
}

}  // namespace
}  // namespace chambercal::ingest
