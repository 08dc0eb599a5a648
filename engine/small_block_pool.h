// Per-size free lists for small heap blocks (up to 496 bytes): the shared_ptr control blocks of tensors and
// storages (engine/tensor.cpp) and the storage arena's map nodes (engine/storage_arena.h). A freed block goes
// back to its size's list, so a warm forward pass or training step asks the system for nothing.
#pragma once

#include <cstddef>

namespace omniloc::detail {

void* small_block_allocate(size_t bytes);
void small_block_deallocate(void* p, size_t bytes);

// A standard allocator over those lists (std::allocate_shared, std::map, std::set).
template <class T>
struct PoolAllocator {
  using value_type = T;
  PoolAllocator() = default;
  template <class U>
  PoolAllocator(const PoolAllocator<U>&) {}  // NOLINT: rebinding, as std::allocator
  T* allocate(size_t n) { return static_cast<T*>(small_block_allocate(n * sizeof(T))); }
  void deallocate(T* p, size_t n) { small_block_deallocate(p, n * sizeof(T)); }
  template <class U>
  bool operator==(const PoolAllocator<U>&) const {
    return true;
  }
};

}  // namespace omniloc::detail
