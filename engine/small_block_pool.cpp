#include "engine/small_block_pool.h"

#include <mutex>
#include <new>

namespace omniloc::detail {

namespace {

class SmallBlockPool {
 public:
  void* allocate(size_t bytes) {
    const size_t cls = (bytes + kGranule - 1) / kGranule;
    if (cls >= kClasses) return ::operator new(bytes);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (Block* b = heads_[cls]) {
        heads_[cls] = b->next;
        --counts_[cls];
        return b;
      }
    }
    return ::operator new(cls * kGranule);
  }
  void deallocate(void* p, size_t bytes) {
    const size_t cls = (bytes + kGranule - 1) / kGranule;
    if (cls < kClasses) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (counts_[cls] < kMaxFreePerClass) {
        auto* b = static_cast<Block*>(p);
        b->next = heads_[cls];
        heads_[cls] = b;
        ++counts_[cls];
        return;
      }
    }
    ::operator delete(p);
  }

 private:
  struct Block {
    Block* next;
  };
  static constexpr size_t kGranule = 16, kClasses = 32;  // blocks up to 496 bytes
  static constexpr size_t kMaxFreePerClass = size_t(1) << 16;
  std::mutex mutex_;
  Block* heads_[kClasses] = {};
  size_t counts_[kClasses] = {};
};

SmallBlockPool& small_pool() {
  static SmallBlockPool* pool = new SmallBlockPool();  // leaked on purpose: blocks may be freed during static teardown
  return *pool;
}

}  // namespace

void* small_block_allocate(size_t bytes) { return small_pool().allocate(bytes); }
void small_block_deallocate(void* p, size_t bytes) { small_pool().deallocate(p, bytes); }

}  // namespace omniloc::detail
