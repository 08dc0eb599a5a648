// Work sharing for the kernels' parallel loops: each thread of a team starts on its own contiguous share of
// the items, as a static schedule would give it, and a thread that runs out takes items from the far end of
// the share with the most left, but never the first item of another team member's share: so every thread runs
// at least one item of its own at every call, and its lazily grown scratch is sized by the warm-up calls.
//
//   BalancedRange range(items, threads);
//   #pragma omp parallel num_threads(threads)
//   range.run(omp_get_thread_num(), [&](int64_t item) { ... });
//
// Why not a static schedule: this machine's two cores are not equally fast. Measured with both busy on the same
// private work (tools in docs/threading.md): core 0 takes 1.24x as long as core 1 on the grouped and depthwise
// kernels, 1.09x on the direct 1x1 kernel, 1.04x on the GEMM (its FMA peak is the same; its L1 and L2 reads are
// 10-30 % slower, as if a neighbour shared them). A static split waits for the slower core at every layer.
// Why not a dynamic one: consecutive layers then hand a thread another part of the image, whose activations
// sit in the other core's cache (docs/gemm.md, "Threading"). Here a thread keeps its own share but for what
// the faster one takes off its end, so most of what it reads is still what it wrote.
#pragma once

#include <atomic>
#include <cstdint>

namespace omniloc {

class BalancedRange {
 public:
  // Items [0, items) for a team of `threads` (>= 1). Up to kMaxShares threads own a share each; beyond that
  // several threads take from one share's front, which stays correct.
  BalancedRange(int64_t items, int threads);
  BalancedRange(const BalancedRange&) = delete;
  BalancedRange& operator=(const BalancedRange&) = delete;

  // The next item for thread `thread` of a team of `team` threads, or -1 when nothing is left for it. Each item
  // is handed out exactly once, whichever threads call this and in whatever order. The first item of the share
  // of a thread in the team (thread id < team) is never taken by another: each thread of the team runs at least
  // one of its own items (see take_back), and a share whose owner is not in the team can be taken whole.
  int64_t next(int thread, int team);
  // The same with the calling OpenMP team's size (1 outside a parallel region).
  int64_t next(int thread);

  template <class Body>
  void run(int thread, Body&& body) {
    for (int64_t item = next(thread); item >= 0; item = next(thread)) body(item);
  }

  static constexpr int kMaxShares = 64;

 private:
  // A share's [begin, end) in one word, so the owner taking from the front and a thief taking from the end
  // agree through one compare-exchange. Each on its own cache line: the owner updates it once per item.
  struct alignas(64) Share {
    std::atomic<uint64_t> range{0};
    uint32_t first = 0;  // the share's first item, kept for its owner
  };
  static uint64_t pack(uint32_t begin, uint32_t end) { return uint64_t(end) << 32 | begin; }
  bool take_front(int share, int64_t& item);
  bool take_back(int share, bool owner_in_team, int64_t& item);

  Share shares_[kMaxShares];
  int count_ = 1;
};

}  // namespace omniloc
