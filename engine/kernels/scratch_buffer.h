// Per-thread kernel scratch: 64-byte aligned, grown on demand and reused across calls. Declared
// `static thread_local` at the point of use; OpenMP keeps its worker threads, so in steady state this is one
// allocation per thread and use site, never one per call (the localizer's zero-allocation guarantee).
#pragma once

#include <cstdint>
#include <cstdlib>
#include <new>

#include "engine/page_memory.h"

namespace omniloc::kernels {

template <class T>
class BasicScratchBuffer {
 public:
  BasicScratchBuffer() = default;
  BasicScratchBuffer(const BasicScratchBuffer&) = delete;
  BasicScratchBuffer& operator=(const BasicScratchBuffer&) = delete;
  ~BasicScratchBuffer() { release(); }
  // At least `n` elements; the contents are unspecified (whatever the last user left).
  T* get(int64_t n) {
    if (n > capacity_) {
      release();
      bytes_ = (static_cast<size_t>(n) * sizeof(T) + 63) / 64 * 64;
      // Big scratch (the GEMM's packed blocks, which live in L2) in whole huge pages: see page_memory.h.
      if (bytes_ >= kMappedFromBytes) data_ = static_cast<T*>(map_pages(bytes_, true));
      else data_ = static_cast<T*>(std::aligned_alloc(64, bytes_));
      if (!data_) throw std::bad_alloc();
      capacity_ = n;
    }
    return data_;
  }

 private:
  static constexpr size_t kMappedFromBytes = size_t(256) << 10;
  void release() {
    if (bytes_ >= kMappedFromBytes) unmap_pages(data_, bytes_, true);
    else std::free(data_);
    data_ = nullptr;
    capacity_ = 0;
    bytes_ = 0;
  }
  T* data_ = nullptr;
  int64_t capacity_ = 0;
  size_t bytes_ = 0;
};
using ScratchBuffer = BasicScratchBuffer<float>;

}  // namespace omniloc::kernels
