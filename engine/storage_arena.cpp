#include "engine/storage_arena.h"

#include <sys/mman.h>

#include <algorithm>

#include "engine/page_memory.h"

namespace omniloc {

namespace {
// Address space is made accessible in steps of this much, so that a growing span costs few mprotect calls.
constexpr size_t kCommitStep = size_t(64) << 20;
}  // namespace

StorageArena::StorageArena(size_t reserve_bytes, bool huge_pages) {
  reserve_bytes = (reserve_bytes + kHugePageBytes - 1) / kHugePageBytes * kHugePageBytes;
  if (reserve_bytes == 0) return;
  // PROT_NONE: address space only, nothing counted against the commit limit until commit_to opens it.
  const size_t span = reserve_bytes + kHugePageBytes;
  void* raw = ::mmap(nullptr, span, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
  if (raw == MAP_FAILED) return;
  mapping_ = static_cast<char*>(raw);
  mapping_bytes_ = span;
  const auto start = reinterpret_cast<uintptr_t>(raw);
  base_ = reinterpret_cast<char*>((start + kHugePageBytes - 1) & ~(uintptr_t(kHugePageBytes) - 1));
  reserved_ = reserve_bytes;
  // The advice is a flag of the mapping, kept by the parts mprotect splits it into.
  if (huge_pages) ::madvise(base_, reserved_, MADV_HUGEPAGE);
}

StorageArena::~StorageArena() {
  if (mapping_) ::munmap(mapping_, mapping_bytes_);
}

bool StorageArena::commit_to(size_t end) {
  if (end <= committed_) return true;
  if (end > reserved_) return false;
  const size_t target = std::min(reserved_, std::max(end, committed_ + kCommitStep));
  const size_t to = (target + kHugePageBytes - 1) / kHugePageBytes * kHugePageBytes;
  if (::mprotect(base_ + committed_, std::min(to, reserved_) - committed_, PROT_READ | PROT_WRITE) != 0) {
    // Refused at the step's size (the commit limit): try the bare need.
    if (::mprotect(base_ + committed_, end - committed_, PROT_READ | PROT_WRITE) != 0) return false;
    committed_ = end;
    return true;
  }
  committed_ = std::min(to, reserved_);
  return true;
}

void StorageArena::remove_free(ByOffset::iterator it) {
  size_index(it->second).erase({it->second.bytes, it->first});
  free_bytes_ -= it->second.bytes;
  resident_free_bytes_ -= it->second.resident;
  by_offset_.erase(it);
}

void StorageArena::add_free(size_t offset, Range r) {
  auto next = by_offset_.lower_bound(offset);
  if (next != by_offset_.end() && next->first == offset + r.bytes) {
    r.bytes += next->second.bytes;
    r.resident += next->second.resident;
    auto after = std::next(next);
    remove_free(next);
    next = after;
  }
  if (next != by_offset_.begin()) {
    auto prev = std::prev(next);
    if (prev->first + prev->second.bytes == offset) {
      offset = prev->first;
      r.bytes += prev->second.bytes;
      r.resident += prev->second.resident;
      remove_free(prev);
    }
  }
  by_offset_.emplace(offset, r);
  size_index(r).emplace(r.bytes, offset);
  free_bytes_ += r.bytes;
  resident_free_bytes_ += r.resident;
}

void* StorageArena::take(size_t offset, size_t need) {
  const auto it = by_offset_.find(offset);
  const Range r = it->second;
  remove_free(it);
  if (r.bytes > need) {
    // A range partly given back (a released block merged with kept ones) asks the kernel which of the taken
    // pages are resident, so that the rest's count stays exact.
    size_t left = 0;
    if (r.resident == r.bytes) left = r.bytes - need;
    else if (r.resident > 0) left = r.resident - std::min(r.resident, resident_bytes(offset, need));
    add_free(offset + need, {r.bytes - need, std::min(left, r.bytes - need)});
  }
  return base_ + offset;
}

void* StorageArena::grow(size_t need) {
  size_t offset = top_;
  if (!by_offset_.empty()) {
    const auto last = std::prev(by_offset_.end());
    if (last->first + last->second.bytes == top_) offset = last->first;
  }
  if (need > reserved_ - offset || !commit_to(offset + need)) return nullptr;
  if (offset < top_) remove_free(by_offset_.find(offset));
  top_ = offset + need;
  return base_ + offset;
}

void* StorageArena::allocate(size_t bytes) {
  if (!base_) return nullptr;
  const size_t need = rounded(std::max<size_t>(bytes, 1));
  const std::pair<size_t, size_t> at_least(need, 0);
  if (const auto fit = resident_by_size_.lower_bound(at_least); fit != resident_by_size_.end())
    return take(fit->second, need);
  if (void* p = grow(need)) return p;
  if (const auto fit = given_back_by_size_.lower_bound(at_least); fit != given_back_by_size_.end())
    return take(fit->second, need);
  return nullptr;
}

size_t StorageArena::resident_bytes(size_t offset, size_t bytes) const {
  unsigned char vec[256];
  size_t resident = 0;
  for (size_t done = 0; done < bytes;) {
    const size_t chunk = std::min(bytes - done, sizeof(vec) * kGranule);
    if (::mincore(base_ + offset + done, chunk, vec) != 0) return bytes;  // unknown: count it all
    for (size_t i = 0; i < chunk / kGranule; ++i) resident += (vec[i] & 1) ? kGranule : 0;
    done += chunk;
  }
  return resident;
}

void StorageArena::deallocate(void* p, size_t bytes, bool released) {
  const size_t size = rounded(std::max<size_t>(bytes, 1));
  if (released) ::madvise(p, size, MADV_DONTNEED);
  add_free(static_cast<size_t>(static_cast<char*>(p) - base_), {size, released ? 0 : size});
}

size_t StorageArena::release_free_pages() {
  const size_t was = resident_free_bytes_;
  for (auto& [offset, r] : by_offset_) {
    if (r.resident == 0) continue;
    ::madvise(base_ + offset, r.bytes, MADV_DONTNEED);
    resident_by_size_.erase({r.bytes, offset});
    given_back_by_size_.emplace(r.bytes, offset);
    r.resident = 0;
  }
  resident_free_bytes_ = 0;
  return was;
}

}  // namespace omniloc
