// engine/storage_arena.h: best fit, split and coalesce, no overlap of live blocks, growth only when nothing
// resident fits, ranges given back taken last, the fallback when the reservation is full; and Storage's use of it (freed buffers serve other sizes).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/random.h"
#include "engine/storage_arena.h"
#include "engine/tensor.h"

namespace omniloc {

namespace {

constexpr size_t kPage = StorageArena::kGranule;
constexpr size_t kMiB = size_t(1) << 20;

char* as_chars(void* p) { return static_cast<char*>(p); }

}  // namespace

TEST(StorageArena, ReusesAFreedBlockAndRoundsToPages) {
  StorageArena a(64 * kMiB);
  ASSERT_TRUE(a.valid());
  void* p = a.allocate(100000);
  ASSERT_NE(p, nullptr);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(p) % kPage, 0u);
  EXPECT_EQ(a.extent(), 25 * kPage);  // 100000 bytes: 24.4 pages
  a.deallocate(p, 100000);
  EXPECT_EQ(a.free_bytes(), 25 * kPage);
  EXPECT_EQ(a.allocate(99000), p);    // the same 25 pages
  EXPECT_EQ(a.extent(), 25 * kPage);  // no growth
  EXPECT_EQ(a.live_bytes(), 25 * kPage);
  EXPECT_EQ(a.free_ranges(), 0u);
}

TEST(StorageArena, BestFitSplitsTheSmallestRangeThatHolds) {
  StorageArena a(64 * kMiB);
  // Free ranges of 8, 3 and 5 pages with live separators between them.
  std::vector<size_t> pages = {8, 1, 3, 1, 5, 1};
  std::vector<char*> blocks;
  for (size_t n : pages) blocks.push_back(as_chars(a.allocate(n * kPage)));
  for (size_t i : {0, 2, 4}) a.deallocate(blocks[i], pages[i] * kPage);
  EXPECT_EQ(a.free_ranges(), 3u);
  EXPECT_EQ(a.free_bytes(), 16 * kPage);
  // 4 pages: the 5-page range, not the first (8) one; its last page stays free.
  EXPECT_EQ(a.allocate(4 * kPage), blocks[4]);
  EXPECT_EQ(a.free_bytes(), 12 * kPage);
  // 3 pages: the exact 3-page range.
  EXPECT_EQ(a.allocate(3 * kPage), blocks[2]);
  // 1 page: the 1-page remainder of the 5-page range.
  EXPECT_EQ(a.allocate(kPage), blocks[4] + 4 * kPage);
  // 9 pages: nothing free holds it, so the span grows at the top.
  const size_t before = a.extent();
  EXPECT_EQ(a.allocate(9 * kPage), as_chars(blocks[0]) + before);
  EXPECT_EQ(a.extent(), before + 9 * kPage);
}

TEST(StorageArena, FreedNeighboursCoalesceIntoOneRange) {
  StorageArena a(64 * kMiB);
  char* x = as_chars(a.allocate(2 * kPage));
  char* y = as_chars(a.allocate(3 * kPage));
  char* z = as_chars(a.allocate(4 * kPage));
  void* guard = a.allocate(kPage);  // keeps z's range from touching the top
  a.deallocate(x, 2 * kPage);
  a.deallocate(z, 4 * kPage);
  EXPECT_EQ(a.free_ranges(), 2u);
  a.deallocate(y, 3 * kPage);
  EXPECT_EQ(a.free_ranges(), 1u);
  EXPECT_EQ(a.largest_free_range(), 9 * kPage);
  // One block of all nine pages fits where the three were, without growing.
  EXPECT_EQ(a.allocate(9 * kPage), x);
  EXPECT_EQ(a.extent(), 10 * kPage);
  (void)guard;
}

TEST(StorageArena, AFreeRangeAtTheTopGrowsByTheDifferenceOnly) {
  StorageArena a(64 * kMiB);
  void* keep = a.allocate(kPage);
  char* last = as_chars(a.allocate(3 * kPage));
  a.deallocate(last, 3 * kPage);
  EXPECT_EQ(a.allocate(5 * kPage), last);  // starts in the free range at the top
  EXPECT_EQ(a.extent(), 6 * kPage);
  (void)keep;
}

// A random sequence of allocations and frees, against a model of the live blocks: no two live blocks overlap,
// every live block keeps what was written into it, and live + free = extent at every step.
TEST(StorageArena, RandomTrafficNeverOverlapsAndKeepsContents) {
  StorageArena a(512 * kMiB);
  Rng rng(7);
  struct Live {
    char* p;
    size_t bytes;
    unsigned char tag;
  };
  std::vector<Live> live;
  size_t live_bytes = 0;
  for (int step = 0; step < 3000; ++step) {
    const bool alloc = live.empty() || (live.size() < 64 && rng.uniform(0.0f, 1.0f) < 0.55f);
    if (alloc) {
      const size_t bytes = 1 + static_cast<size_t>(rng.uniform_int(40)) * 3000 + rng.uniform_int(kPage);
      char* p = as_chars(a.allocate(bytes));
      ASSERT_NE(p, nullptr);
      const auto tag = static_cast<unsigned char>(step);
      std::memset(p, tag, bytes);
      for (const Live& l : live) ASSERT_TRUE(p + bytes <= l.p || l.p + l.bytes <= p) << "overlap at step " << step;
      live.push_back({p, bytes, tag});
      live_bytes += StorageArena::rounded(bytes);
    } else {
      const size_t i = static_cast<size_t>(rng.uniform_int(static_cast<int>(live.size())));
      const Live l = live[i];
      ASSERT_EQ(static_cast<unsigned char>(l.p[0]), l.tag);
      ASSERT_EQ(static_cast<unsigned char>(l.p[l.bytes / 2]), l.tag);
      ASSERT_EQ(static_cast<unsigned char>(l.p[l.bytes - 1]), l.tag);
      a.deallocate(l.p, l.bytes);
      live.erase(live.begin() + static_cast<std::ptrdiff_t>(i));
      live_bytes -= StorageArena::rounded(l.bytes);
    }
    ASSERT_EQ(a.live_bytes(), live_bytes);
    ASSERT_EQ(a.live_bytes() + a.free_bytes(), a.extent());
  }
  // Everything freed: one range, the whole extent.
  for (const Live& l : live) a.deallocate(l.p, l.bytes);
  EXPECT_EQ(a.free_ranges(), 1u);
  EXPECT_EQ(a.free_bytes(), a.extent());
}

TEST(StorageArena, AFullReservationReturnsNullForTheCallerToFallBack) {
  StorageArena a(4 * kMiB);
  void* p = a.allocate(3 * kMiB);
  ASSERT_NE(p, nullptr);
  EXPECT_EQ(a.allocate(2 * kMiB), nullptr);
  a.deallocate(p, 3 * kMiB);
  EXPECT_NE(a.allocate(4 * kMiB), nullptr);  // the whole span once it is free
  EXPECT_EQ(a.allocate(kPage), nullptr);
}

TEST(StorageArena, ReleasedPagesReadZeroAndAreNotCountedResident) {
  StorageArena a(64 * kMiB);
  char* p = as_chars(a.allocate(8 * kPage));
  char* q = as_chars(a.allocate(8 * kPage));
  std::memset(p, 0x5a, 8 * kPage);
  std::memset(q, 0x5a, 8 * kPage);
  a.deallocate(p, 8 * kPage);
  a.deallocate(q, 8 * kPage, /*released=*/true);
  EXPECT_EQ(a.resident_free_bytes(), 8 * kPage);  // p's pages are kept, q's given back
  EXPECT_EQ(q[0], 0);
  EXPECT_EQ(a.release_free_pages(), 8 * kPage);
  EXPECT_EQ(a.resident_free_bytes(), 0u);
  EXPECT_EQ(p[100], 0);
  EXPECT_EQ(a.free_bytes(), 16 * kPage);  // still free for reuse
  EXPECT_EQ(a.allocate(16 * kPage), p);
}

// A range given back to the kernel is the last choice: a request grows the span rather than take it (its
// pages would fault in again, on 4 KiB pages), a resident range that fits comes first, and when the
// reservation has no room left the given-back range serves.
TEST(StorageArena, RangesGivenBackAreTakenLast) {
  StorageArena a(4 * kMiB);
  char* released = as_chars(a.allocate(kMiB));
  char* kept = as_chars(a.allocate(kMiB));
  void* guard = a.allocate(kPage);
  a.deallocate(released, kMiB, /*released=*/true);
  a.deallocate(kept, kMiB);
  EXPECT_EQ(a.free_ranges(), 1u);  // merged: one range, resident in part, so a resident one
  EXPECT_EQ(a.allocate(kMiB), released);  // best fit at its lowest address, resident range or not
  a.deallocate(released, kMiB, /*released=*/true);
  a.release_free_pages();  // now wholly given back
  EXPECT_EQ(a.resident_free_bytes(), 0u);
  char* grown = as_chars(a.allocate(kMiB));
  EXPECT_EQ(grown, as_chars(guard) + kPage);  // the top, not the 2 MiB given back
  a.deallocate(grown, kMiB);                  // resident: the next request of its size takes it
  EXPECT_EQ(a.allocate(kMiB), grown);
  // No room at the top for 1.5 MiB more (4 MiB reserved, 3 MiB + a page handed out): the given-back range.
  EXPECT_EQ(a.allocate(kMiB + kMiB / 2), released);
  EXPECT_EQ(a.largest_free_range(), kMiB / 2);
}

// A kept block merged with a released one: taking the kept half leaves a range counted as not resident, and
// taking the released half from a fresh merge leaves the kept half counted (mincore, not a guess).
TEST(StorageArena, ResidentCountStaysExactAcrossMixedRanges) {
  StorageArena a(64 * kMiB);
  char* p = as_chars(a.allocate(8 * kPage));
  char* q = as_chars(a.allocate(8 * kPage));
  void* guard = a.allocate(kPage);
  std::memset(p, 1, 8 * kPage);
  std::memset(q, 1, 8 * kPage);
  a.deallocate(p, 8 * kPage);
  a.deallocate(q, 8 * kPage, /*released=*/true);
  ASSERT_EQ(a.free_ranges(), 1u);
  EXPECT_EQ(a.resident_free_bytes(), 8 * kPage);
  EXPECT_EQ(a.allocate(8 * kPage), p);
  EXPECT_EQ(a.resident_free_bytes(), 0u);  // what is left is q's released pages
  a.deallocate(p, 8 * kPage);
  EXPECT_EQ(a.allocate(12 * kPage), p);   // p's 8 resident pages and 4 of q's
  EXPECT_EQ(a.resident_free_bytes(), 0u);
  (void)guard;
}

// Storage: the training step's pattern that a per-size cache handles badly. Twelve 8 MiB "activations" die,
// then six 16 MiB "gradients" are made: they fit in the freed span, so the storage in use does not grow. (Big
// blocks, so that no free range an earlier test left behind fits them better than the freed activations.)
TEST(StorageArena, FreedStoragesServeOtherSizes) {
  const char* off = std::getenv("OMNILOC_STORAGE_ARENA");
  if (off && std::string(off) == "0") GTEST_SKIP() << "OMNILOC_STORAGE_ARENA=0: the per-size cache serves storages";
  release_cached_storage();
  const int64_t block = int64_t(8) << 18;  // 8 MiB of floats
  const size_t before = storage_bytes_in_use();
  const size_t live_before = storage_bytes_live();
  {
    std::vector<Tensor> acts;
    for (int i = 0; i < 12; ++i) acts.push_back(Tensor::full({block}, float(i)));
    EXPECT_EQ(storage_bytes_live() - live_before, 96 * kMiB);
  }
  const size_t after_forward = storage_bytes_in_use();
  EXPECT_EQ(storage_bytes_live(), live_before);
  EXPECT_EQ(after_forward - before, 96 * kMiB);  // the freed blocks stay resident for reuse
  std::vector<Tensor> grads;
  for (int i = 0; i < 6; ++i) {
    grads.push_back(Tensor::full({2 * block}, float(i)));
    EXPECT_EQ(grads.back().data()[2 * block - 1], float(i));
  }
  // The old per-size cache would hold the twelve 8 MiB blocks beside the six 16 MiB ones: 96 MiB more.
  EXPECT_EQ(storage_bytes_in_use(), after_forward);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(grads[static_cast<size_t>(i)].data()[0], float(i));
}

}  // namespace omniloc
