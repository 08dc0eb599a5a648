// Page-granular memory straight from the kernel, for the big buffers: activations (Storage), the GEMM's packing
// scratch and packed weights. Two reasons not to take them from malloc:
//  * a fresh 4 KiB page costs ~11 us to fault in on this kind of VM (0.37 GB/s first touch; a transparent huge
//    page of 2 MiB, ~110 us: 18 GB/s), so big buffers are 2 MiB-aligned and asked to be backed by huge pages;
//  * with 4 KiB pages the physical page colours of a buffer, and so which L2 sets its lines compete for, differ
//    from one process to the next: the GEMM's L2-resident blocks (the packed A block, the B micro-panels) then
//    conflict more in some processes than in others. Within a 2 MiB page the cache index is the virtual one.
#pragma once

#include <cstddef>

namespace omniloc {

inline constexpr size_t kHugePageBytes = size_t(2) << 20;

// At least `bytes` of zeroed memory, page-aligned; from kHugePageBytes up (or with round_to_huge, any size
// rounded up to whole huge pages) 2 MiB-aligned and advised for transparent huge pages. Throws std::bad_alloc.
void* map_pages(size_t bytes, bool round_to_huge = false);
// Gives back a block from map_pages, with the same bytes and round_to_huge.
void unmap_pages(void* p, size_t bytes, bool round_to_huge = false);

}  // namespace omniloc
