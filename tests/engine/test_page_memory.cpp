// page_memory.h: the page-granular blocks behind Storage, the GEMM's scratch and packed weights.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>

#include "engine/kernels/scratch_buffer.h"
#include "engine/page_memory.h"
#include "engine/tensor.h"

namespace omniloc {

namespace {

uintptr_t address(const void* p) { return reinterpret_cast<uintptr_t>(p); }

// Every byte readable as zero (fresh anonymous pages), then writable end to end.
void expect_zeroed_and_writable(unsigned char* p, size_t bytes) {
  size_t nonzero = 0;
  for (size_t i = 0; i < bytes; i += 509) nonzero += p[i] != 0;
  nonzero += p[bytes - 1] != 0;
  EXPECT_EQ(nonzero, 0u);
  std::memset(p, 0xa5, bytes);
  EXPECT_EQ(p[0], 0xa5);
  EXPECT_EQ(p[bytes - 1], 0xa5);
}

}  // namespace

TEST(PageMemory, SmallBlocksArePageAlignedAndZeroed) {
  for (size_t bytes : {size_t(1), size_t(4095), size_t(4097), size_t(300000)}) {
    auto* p = static_cast<unsigned char*>(map_pages(bytes));
    EXPECT_EQ(address(p) % 4096, 0u) << bytes;
    expect_zeroed_and_writable(p, bytes);
    unmap_pages(p, bytes);
  }
}

TEST(PageMemory, BigBlocksAreHugePageAligned) {
  // An odd size past two huge pages: the trimmed head and tail must leave exactly a usable, aligned block.
  for (size_t bytes : {kHugePageBytes, 2 * kHugePageBytes + 12345}) {
    auto* p = static_cast<unsigned char*>(map_pages(bytes));
    EXPECT_EQ(address(p) % kHugePageBytes, 0u) << bytes;
    expect_zeroed_and_writable(p, bytes);
    unmap_pages(p, bytes);
  }
}

TEST(PageMemory, RoundedBlocksSpanWholeHugePages) {
  const size_t bytes = 300 << 10;
  auto* p = static_cast<unsigned char*>(map_pages(bytes, true));
  EXPECT_EQ(address(p) % kHugePageBytes, 0u);
  expect_zeroed_and_writable(p, kHugePageBytes);  // the whole rounded block is ours
  unmap_pages(p, bytes, true);
}

TEST(PageMemory, ScratchBufferGrowsAcrossTheMappedThreshold) {
  kernels::ScratchBuffer scratch;
  for (int64_t n : {int64_t(100), int64_t(70000), int64_t(3) << 20, int64_t(1000)}) {
    float* p = scratch.get(n);
    EXPECT_EQ(address(p) % 64, 0u) << n;
    for (int64_t i = 0; i < n; i += 997) p[i] = static_cast<float>(i);
    p[n - 1] = 1.0f;
    EXPECT_EQ(p[n - 1], 1.0f);
  }
}

TEST(PageMemory, BigStoragesRoundTripThroughTheCache) {
  const int64_t n = (int64_t(5) << 20) / 4 + 7;  // 5 MiB and a bit: a huge-page block
  for (int round = 0; round < 2; ++round) {
    Tensor t = Tensor::full({n}, 2.5f);
    EXPECT_EQ(address(t.data()) % 64, 0u);
    EXPECT_EQ(t.data()[0], 2.5f);
    EXPECT_EQ(t.data()[n - 1], 2.5f);
  }
}

}  // namespace omniloc
