#include "engine/balanced_range.h"

#include <omp.h>

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>

namespace omniloc {

BalancedRange::BalancedRange(int64_t items, int threads) {
  if (items < 0 || items > std::numeric_limits<uint32_t>::max())
    throw std::invalid_argument("BalancedRange: " + std::to_string(items) + " items (0 to 2^32 - 1 allowed)");
  count_ = std::clamp(threads, 1, kMaxShares);
  for (int s = 0; s < count_; ++s) {
    shares_[s].first = static_cast<uint32_t>(items * s / count_);
    shares_[s].range.store(pack(shares_[s].first, static_cast<uint32_t>(items * (s + 1) / count_)),
                           std::memory_order_relaxed);
  }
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

// The last item of `share`, unless it is the share's first and the share's owner, a member of this team, has not
// taken it yet: every thread that joins the team then runs at least one item of its own (its per-thread scratch,
// grown lazily by the kernels, is sized by the warm-up calls, so a warm call does not allocate; a late thread
// that found all its items taken allocated in a later call, tests/localization/test_localizer_alloc.cpp).
bool BalancedRange::take_back(int share, bool owner_in_team, int64_t& item) {
  const uint32_t first = shares_[share].first;
  uint64_t r = shares_[share].range.load(std::memory_order_relaxed);
  for (;;) {
    const uint32_t begin = static_cast<uint32_t>(r), end = static_cast<uint32_t>(r >> 32);
    if (begin >= end || (owner_in_team && begin == first && end - 1 == first)) return false;
    if (shares_[share].range.compare_exchange_weak(r, pack(begin, end - 1), std::memory_order_relaxed)) {
      item = end - 1;
      return true;
    }
  }
}

int64_t BalancedRange::next(int thread) { return next(thread, omp_in_parallel() ? omp_get_num_threads() : 1); }

// Relaxed order is enough: the items' inputs were written before the parallel region began and their outputs
// are read after its closing barrier; the counters only decide who computes what.
int64_t BalancedRange::next(int thread, int team) {
  int64_t item = -1;
  const int own = (thread < 0 ? 0 : thread) % count_;
  if (take_front(own, item)) return item;
  for (;;) {
    int victim = -1;
    uint32_t most = 0;
    for (int s = 0; s < count_; ++s) {
      const uint64_t r = shares_[s].range.load(std::memory_order_relaxed);
      const uint32_t begin = static_cast<uint32_t>(r), end = static_cast<uint32_t>(r >> 32);
      uint32_t left = end > begin ? end - begin : 0;
      if (left > 0 && s < team && begin == shares_[s].first) --left;  // its owner's first item is kept for it
      if (left > most) most = left, victim = s;
    }
    if (victim < 0) return -1;
    if (take_back(victim, victim < team, item)) return item;
  }
}

}  // namespace omniloc
