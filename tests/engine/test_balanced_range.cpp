// BalancedRange (engine/balanced_range.h): every item handed out exactly once, each thread starting on its
// own share, a thread that finishes taking from the end of another's share, but never a team member's first.
#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

#include "engine/balanced_range.h"

namespace omniloc {
namespace {

// Runs the range on a team of `threads` and returns, per item, the thread that took it (-1: never handed out;
// -2: handed out more than once).
std::vector<int> takers(int64_t items, int threads) {
  std::vector<std::atomic<int>> taker(static_cast<size_t>(items));
  for (auto& t : taker) t.store(-1);
  BalancedRange range(items, threads);
#pragma omp parallel num_threads(threads)
  range.run(omp_get_thread_num(), [&](int64_t item) {
    int expected = -1;
    if (!taker[static_cast<size_t>(item)].compare_exchange_strong(expected, omp_get_thread_num()))
      taker[static_cast<size_t>(item)].store(-2);
  });
  std::vector<int> out;
  for (auto& t : taker) out.push_back(t.load());
  return out;
}

TEST(BalancedRange, EveryItemExactlyOnce) {
  for (int threads : {1, 2, 3, 8})
    for (int64_t items : {0, 1, 2, 5, 63, 1000}) {
      const std::vector<int> t = takers(items, threads);
      for (int64_t i = 0; i < items; ++i)
        ASSERT_GE(t[static_cast<size_t>(i)], 0) << items << " items, " << threads << " threads, item " << i;
    }
}

TEST(BalancedRange, OneThreadTakesItemsInOrder) {
  BalancedRange range(6, 1);  // outside a parallel region: a team of one
  std::vector<int64_t> order;
  range.run(0, [&](int64_t item) { order.push_back(item); });
  EXPECT_EQ(order, (std::vector<int64_t>{0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(range.next(0), -1);
}

// Called from one thread with several thread ids: each id gets its own share's front first, then the end of
// the share with the most left. Items 0-9 in shares [0, 3) [3, 6) [6, 10) for three threads.
TEST(BalancedRange, OwnShareFirstThenTheFullestShareFromItsEnd) {
  BalancedRange range(10, 3);
  EXPECT_EQ(range.next(0, 3), 0);
  EXPECT_EQ(range.next(1, 3), 3);
  EXPECT_EQ(range.next(2, 3), 6);
  EXPECT_EQ(range.next(0, 3), 1);
  EXPECT_EQ(range.next(0, 3), 2);
  // Thread 0's share is done: [4, 6) and [7, 10) are left, the larger gives its last item; then they tie at
  // two items each and the first share gives its last.
  EXPECT_EQ(range.next(0, 3), 9);
  EXPECT_EQ(range.next(0, 3), 5);
  EXPECT_EQ(range.next(1, 3), 4);
  EXPECT_EQ(range.next(1, 3), 8);
  EXPECT_EQ(range.next(2, 3), 7);
  EXPECT_EQ(range.next(2, 3), -1);
  EXPECT_EQ(range.next(0, 3), -1);
}

// A thread of the team that has not started yet keeps its share's first item: the others take the rest of its
// share and then get nothing, and it runs that one item when it comes. A share whose owner is not in the team
// (a team of one for a range made for two) is taken whole.
TEST(BalancedRange, AThreadThatComesLateStillRunsItsFirstItem) {
  BalancedRange range(10, 2);
  std::vector<int64_t> early;
  for (int64_t item = range.next(1, 2); item >= 0; item = range.next(1, 2)) early.push_back(item);
  EXPECT_EQ(early, (std::vector<int64_t>{5, 6, 7, 8, 9, 4, 3, 2, 1}));
  EXPECT_EQ(range.next(0, 2), 0);
  EXPECT_EQ(range.next(0, 2), -1);
  EXPECT_EQ(range.next(1, 2), -1);

  BalancedRange alone(10, 2);
  std::vector<int64_t> all;
  for (int64_t item = alone.next(0, 1); item >= 0; item = alone.next(0, 1)) all.push_back(item);
  EXPECT_EQ(all, (std::vector<int64_t>{0, 1, 2, 3, 4, 9, 8, 7, 6, 5}));
}

// A slow thread keeps a prefix of its share, the fast one takes the rest of it from the end: the split point
// follows the speeds, each thread's items stay contiguous (its part of the image).
TEST(BalancedRange, FastThreadTakesTheSlowThreadsTail) {
  const int64_t items = 40;
  std::vector<int> taker(items, -1);
  BalancedRange range(items, 2);
  std::atomic<bool> slow_started{false};
  int team = 0;
#pragma omp parallel num_threads(2)
  {
    const int t = omp_get_thread_num();
    if (t == 0) team = omp_get_num_threads();
    // The fast thread starts once the slow one has its first item, however the two were scheduled.
    if (t == 1)
      while (!slow_started.load()) std::this_thread::yield();
    range.run(t, [&](int64_t item) {
      taker[static_cast<size_t>(item)] = t;
      if (t == 0) {
        slow_started.store(true);
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    });
  }
  ASSERT_EQ(team, 2) << "OpenMP gave a team of " << team << " for num_threads(2)";
  int64_t split = 0;
  while (split < items && taker[static_cast<size_t>(split)] == 0) ++split;
  for (int64_t i = split; i < items; ++i) ASSERT_EQ(taker[static_cast<size_t>(i)], 1) << "item " << i;
  // Thread 1's own 20 items take microseconds, thread 0's 2 ms each: thread 1 takes most of thread 0's share.
  EXPECT_GE(split, 1);
  EXPECT_LT(split, items / 2);
}

TEST(BalancedRange, MoreThreadsThanSharesStillHandsOutEachItemOnce) {
  const int threads = BalancedRange::kMaxShares + 6;
  BalancedRange range(500, threads);
  std::vector<int> seen(500, 0);
  for (int round = 0; round < 500; ++round) {
    const int64_t item = range.next(round % threads, threads);
    ASSERT_GE(item, 0);
    ++seen[static_cast<size_t>(item)];
  }
  EXPECT_EQ(range.next(threads - 1, threads), -1);
  for (int s : seen) EXPECT_EQ(s, 1);
}

TEST(BalancedRange, RejectsCountsOutsideItsRange) {
  EXPECT_THROW(BalancedRange(-1, 2), std::invalid_argument);
  EXPECT_THROW(BalancedRange(int64_t(1) << 33, 2), std::invalid_argument);
}

}  // namespace
}  // namespace omniloc
