#include "engine/balanced_range.h"

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>

namespace omniloc {

BalancedRange::BalancedRange(int64_t items, int threads) {
  if (items < 0 || items > std::numeric_limits<uint32_t>::max())
    throw std::invalid_argument("BalancedRange: " + std::to_string(items) + " items (0 to 2^32 - 1 allowed)");
  count_ = std::clamp(threads, 1, kMaxShares);
  for (int s = 0; s < count_; ++s)
    shares_[s].range.store(pack(static_cast<uint32_t>(items * s / count_),
                                static_cast<uint32_t>(items * (s + 1) / count_)),
                           std::memory_order_relaxed);
}

bool BalancedRange::take_front(int share, int64_t& item) {
  uint64_t r = shares_[share].range.load(std::memory_order_relaxed);
  for (;;) {
    const uint32_t begin = static_cast<uint32_t>(r), end = static_cast<uint32_t>(r >> 32);
    if (begin >= end) return false;
    if (shares_[share].range.compare_exchange_weak(r, pack(begin + 1, end), std::memory_order_relaxed)) {
      item = begin;
      return true;
    }
  }
}

bool BalancedRange::take_back(int share, int64_t& item) {
  uint64_t r = shares_[share].range.load(std::memory_order_relaxed);
  for (;;) {
    const uint32_t begin = static_cast<uint32_t>(r), end = static_cast<uint32_t>(r >> 32);
    if (begin >= end) return false;
    if (shares_[share].range.compare_exchange_weak(r, pack(begin, end - 1), std::memory_order_relaxed)) {
      item = end - 1;
      return true;
    }
  }
}

// Relaxed order is enough: the items' inputs were written before the parallel region began and their outputs
// are read after its closing barrier; the counters only decide who computes what.
int64_t BalancedRange::next(int thread) {
  int64_t item = -1;
  const int own = (thread < 0 ? 0 : thread) % count_;
  if (take_front(own, item)) return item;
  for (;;) {
    int victim = -1;
    uint32_t most = 0;
    for (int s = 0; s < count_; ++s) {
      const uint64_t r = shares_[s].range.load(std::memory_order_relaxed);
      const uint32_t begin = static_cast<uint32_t>(r), end = static_cast<uint32_t>(r >> 32);
      if (end > begin && end - begin > most) most = end - begin, victim = s;
    }
    if (victim < 0) return -1;
    if (take_back(victim, item)) return item;
  }
}

}  // namespace omniloc
