// A best-fit allocator over one reserved span of address space, behind the storage of big tensors (Storage,
// engine/tensor.h, from 64 KiB up).
//
// Why not a cache of freed blocks per size: a training step frees the forward's intermediates, of one set of
// sizes, and then allocates the backward's gradients, of others. A per-size cache keeps the first set for a
// reuse that never comes while the second is mapped anew (MobileNetV3-L batch 16: 546 MiB cached beside 405
// MiB live), and giving blocks back to the kernel instead costs their page faults again every step (~11 us per
// 4 KiB page on this kind of VM). Here a freed block merges with its free neighbours and any later request it
// can hold takes it (the smallest free range that fits, split), so the span's pages, once faulted in, serve
// every size and stay resident; the span grows only when no resident free range fits (the split / coalesce
// scheme of PyTorch's CUDA caching allocator, on one contiguous span). Ranges given back to the kernel are
// taken last (allocate).
//
// Not thread-safe: the caller locks (Storage does). The bookkeeping nodes come from the small-block pool
// (engine/small_block_pool.h), which reuses freed ones, so a warm loop allocates nothing
// (tests/localization/test_localizer_alloc.cpp).
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <map>
#include <set>
#include <utility>

#include "engine/small_block_pool.h"

namespace omniloc {

class StorageArena {
 public:
  // Blocks are whole 4 KiB pages, page-aligned (the kernels want 64 bytes; a page keeps the old mapped blocks'
  // alignment).
  static constexpr size_t kGranule = 4096;

  // Reserves `reserve_bytes` of address space, 2 MiB-aligned, with no memory behind it yet; with `huge_pages`
  // the span is advised for transparent huge pages. valid() is false when the kernel refuses the reservation.
  explicit StorageArena(size_t reserve_bytes, bool huge_pages = true);
  ~StorageArena();
  StorageArena(const StorageArena&) = delete;
  StorageArena& operator=(const StorageArena&) = delete;

  bool valid() const { return base_ != nullptr; }
  // `bytes` rounded up to kGranule: the smallest resident free range that holds it (the lowest address among
  // equals), split; else the top of the span, extended; else the smallest free range given back to the kernel
  // that holds it. Null when none of these can (the caller falls back to mapping the block on its own).
  //
  // Why ranges given back come last: their pages fault in again, zeroed, and the huge pages they were cut
  // from are split for good, so what lands there runs on 4 KiB pages. An inference-only model gives back its
  // plain weights (tens of MB, between the packed ones); best fit then scattered MobileNetV3-L's activations
  // over those holes, and its forward pass took 3.93-4.31 ms against 3.74-4.01 with them compact at the top
  // (six alternating rounds, one thread). Address space is what growing costs, and the reservation is large.
  void* allocate(size_t bytes);
  // `p` and `bytes` as allocate's. With `released`, the block's pages go back to the kernel first (they fault
  // in again, zeroed, when reused): for a block nothing of its size will reuse, such as a weight released for
  // inference.
  void deallocate(void* p, size_t bytes, bool released = false);
  // Gives the pages of every free range back to the kernel; returns the bytes that were counted resident.
  size_t release_free_pages();
  bool contains(const void* p) const {
    const auto a = reinterpret_cast<uintptr_t>(p), b = reinterpret_cast<uintptr_t>(base_);
    return base_ && a >= b && a < b + reserved_;
  }

  static size_t rounded(size_t bytes) { return (bytes + kGranule - 1) / kGranule * kGranule; }
  size_t extent() const { return top_; }                  // bytes of the span handed out so far
  size_t live_bytes() const { return top_ - free_bytes_; }
  size_t free_bytes() const { return free_bytes_; }       // free ranges inside the extent
  // The part of free_bytes() backed by pages: not given back by release_free_pages or a released
  // deallocation (a block counts as touched once it was handed out).
  size_t resident_free_bytes() const { return resident_free_bytes_; }
  size_t free_ranges() const { return by_offset_.size(); }
  size_t largest_free_range() const {
    const size_t warm = resident_by_size_.empty() ? 0 : resident_by_size_.rbegin()->first;
    return std::max(warm, given_back_by_size_.empty() ? 0 : given_back_by_size_.rbegin()->first);
  }

 private:
  struct Range {
    size_t bytes;
    size_t resident;  // how many of its bytes may be backed by pages (<= bytes)
  };
  using ByOffset = std::map<size_t, Range, std::less<>, detail::PoolAllocator<std::pair<const size_t, Range>>>;
  using BySize = std::set<std::pair<size_t, size_t>, std::less<>, detail::PoolAllocator<std::pair<size_t, size_t>>>;

  void add_free(size_t offset, Range r);  // merges with the neighbours
  void remove_free(ByOffset::iterator it);
  // The size index a range belongs in: any resident byte makes it a resident range.
  BySize& size_index(const Range& r) { return r.resident > 0 ? resident_by_size_ : given_back_by_size_; }
  void* take(size_t offset, size_t need);  // the free range at `offset` (at least `need` bytes), split
  void* grow(size_t need);                 // from the top of the span (a free range ending there included)
  bool commit_to(size_t end);  // makes [0, end) of the span accessible
  size_t resident_bytes(size_t offset, size_t bytes) const;  // of [offset, offset + bytes), from mincore

  char* base_ = nullptr;
  char* mapping_ = nullptr;
  size_t mapping_bytes_ = 0;
  size_t reserved_ = 0, committed_ = 0, top_ = 0;
  size_t free_bytes_ = 0, resident_free_bytes_ = 0;
  ByOffset by_offset_;  // offset -> free range
  // (bytes, offset) of each free range, in one of two indexes: ranges with resident pages, and ranges wholly
  // given back (released blocks, release_free_pages).
  BySize resident_by_size_, given_back_by_size_;
};

}  // namespace omniloc
