// Per-thread kernel scratch: 64-byte aligned, grown on demand and reused across calls. Declared
// `static thread_local` at the point of use; OpenMP keeps its worker threads, so in steady state this is one
// allocation per thread and use site, never one per call (the localizer's zero-allocation guarantee).
#pragma once

#include <cstdint>
#include <cstdlib>
#include <new>

namespace omniloc::kernels {

template <class T>
class BasicScratchBuffer {
 public:
  BasicScratchBuffer() = default;
  BasicScratchBuffer(const BasicScratchBuffer&) = delete;
  BasicScratchBuffer& operator=(const BasicScratchBuffer&) = delete;
  ~BasicScratchBuffer() { std::free(data_); }
  // At least `n` elements; the contents are unspecified (whatever the last user left).
  T* get(int64_t n) {
    if (n > capacity_) {
      std::free(data_);
      data_ = nullptr;
      capacity_ = 0;
      const size_t bytes = (static_cast<size_t>(n) * sizeof(T) + 63) / 64 * 64;
      data_ = static_cast<T*>(std::aligned_alloc(64, bytes));
      if (!data_) throw std::bad_alloc();
      capacity_ = n;
    }
    return data_;
  }

 private:
  T* data_ = nullptr;
  int64_t capacity_ = 0;
};
using ScratchBuffer = BasicScratchBuffer<float>;

}  // namespace omniloc::kernels
