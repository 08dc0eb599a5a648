#include "engine/page_memory.h"

#include <sys/mman.h>

#include <cstdint>
#include <cstdlib>
#include <new>

namespace omniloc {

namespace {

constexpr size_t kPageBytes = 4096;

size_t mapped_bytes(size_t bytes, bool round_to_huge) {
  const size_t unit = round_to_huge ? kHugePageBytes : kPageBytes;
  return (bytes + unit - 1) / unit * unit;
}

}  // namespace

void* map_pages(size_t bytes, bool round_to_huge) {
  const size_t used = mapped_bytes(bytes, round_to_huge);
  if (used < kHugePageBytes) {
    void* p = ::mmap(nullptr, used, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw std::bad_alloc();
    return p;
  }
  // Over-map by one huge page, then trim the unaligned head and the tail.
  const size_t span = used + kHugePageBytes;
  char* raw = static_cast<char*>(::mmap(nullptr, span, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0));
  if (raw == MAP_FAILED) throw std::bad_alloc();
  const uintptr_t start = reinterpret_cast<uintptr_t>(raw);
  char* aligned = reinterpret_cast<char*>((start + kHugePageBytes - 1) & ~(uintptr_t(kHugePageBytes) - 1));
  if (aligned > raw) ::munmap(raw, static_cast<size_t>(aligned - raw));
  char* end = aligned + used;
  if (raw + span > end) ::munmap(end, static_cast<size_t>(raw + span - end));
  static const bool huge = !std::getenv("OMNILOC_NO_THP");
  if (huge) ::madvise(aligned, used, MADV_HUGEPAGE);  // advice only: without THP the pages are just 4 KiB
  return aligned;
}

void unmap_pages(void* p, size_t bytes, bool round_to_huge) {
  if (p) ::munmap(p, mapped_bytes(bytes, round_to_huge));
}

}  // namespace omniloc
