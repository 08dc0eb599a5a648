// Per-thread kernel scratch: 64-byte aligned, grown on demand and reused across calls. Declared
// `static thread_local` at the point of use; OpenMP keeps its worker threads, so in steady state this is one
// allocation per thread and use site, never one per call (the localizer's zero-allocation guarantee).
#pragma once

#include <cstdint>
#include <cstdlib>
#include <new>

namespace omniloc::kernels {

class ScratchBuffer {
 public:
  ScratchBuffer() = default;
  ScratchBuffer(const ScratchBuffer&) = delete;
  ScratchBuffer& operator=(const ScratchBuffer&) = delete;
  ~ScratchBuffer() { std::free(data_); }
  // At least `floats` floats; the contents are unspecified (whatever the last user left).
  float* get(int64_t floats) {
    if (floats > capacity_) {
      std::free(data_);
      data_ = nullptr;
      capacity_ = 0;
      const size_t bytes = static_cast<size_t>((floats + 15) / 16 * 16) * sizeof(float);
      data_ = static_cast<float*>(std::aligned_alloc(64, bytes));
      if (!data_) throw std::bad_alloc();
      capacity_ = floats;
    }
    return data_;
  }

 private:
  float* data_ = nullptr;
  int64_t capacity_ = 0;
};

}  // namespace omniloc::kernels
