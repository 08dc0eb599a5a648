// What the reduced-precision linear layers (linear_bf16.h, linear_int8.h) share: the batch cut into groups of at
// most kLinearMaxBatch images, each group reading the weights once, and blocks of outputs handed to the threads;
// and, for the per-ISA rows kernels, the batch size as a template argument.
#pragma once

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <type_traits>

#include "engine/threading.h"

namespace omniloc::kernels::linear_rows_detail {

// A read prefetch of the line at p + offset bytes, non-temporal (weights read once a call need not displace the
// network's activations), computed on integers since it may lie past the array's end: a hint never faults. The
// rows kernels fetch the next row's line as they read each line of this one: the hardware prefetcher alone kept
// too few lines in flight (a read-only loop over 54.5 MB of rows on two cores: 57 GB/s, 80 with this).
inline void prefetch_line(const void* p, int64_t offset) {
  __builtin_prefetch(reinterpret_cast<const void*>(reinterpret_cast<uintptr_t>(p) + static_cast<uintptr_t>(offset)),
                     0, 0);
}

// Images per pass over the weights: the rows kernels keep one or two accumulators per image in registers.
constexpr int kLinearMaxBatch = 8;

// y [batch, out] = the rows kernel's raw sums, rows(w, in, j0, j1, inputs(b0, images), images, y_group, out) for
// outputs [j0, j1) of a group of at most kLinearMaxBatch images from b0; inputs(b0, images) gives what the kernel
// reads for them (the FP32 rows themselves, or linear_int8's quantised copy made once per group). Blocks of 64
// outputs (64 rows of a 9216-wide layer: 0.6-1.2 MB of weights) handed out dynamically; one thread below 1 MB of
// weights, where waking the other costs more than it saves.
template <class Weight, class Rows, class Inputs>
void run_rows(Rows rows, const Weight* w, int64_t out, int64_t in, int64_t weight_bytes, Inputs inputs,
              int64_t batch, float* y) {
  constexpr int64_t kBlock = 64;
  const int64_t blocks = (out + kBlock - 1) / kBlock;
  const bool parallel = !omp_in_parallel() && weight_bytes >= (int64_t(1) << 20) && num_threads() > 1;
  for (int64_t b0 = 0; b0 < batch; b0 += kLinearMaxBatch) {
    const int64_t nb = std::min<int64_t>(kLinearMaxBatch, batch - b0);
    const auto x = inputs(b0, nb);
#pragma omp parallel for schedule(dynamic, 1) num_threads(num_threads()) if (parallel)
    for (int64_t blk = 0; blk < blocks; ++blk)
      rows(w, in, blk * kBlock, std::min(out, (blk + 1) * kBlock), x, nb, y + b0 * out, out);
  }
}

// f(std::integral_constant<int, B>{}) with B = batch, 1 .. kLinearMaxBatch (larger batches: the group size).
template <class F>
void with_batch(int64_t batch, F&& f) {
  switch (batch) {
    case 1: return f(std::integral_constant<int, 1>{});
    case 2: return f(std::integral_constant<int, 2>{});
    case 3: return f(std::integral_constant<int, 3>{});
    case 4: return f(std::integral_constant<int, 4>{});
    case 5: return f(std::integral_constant<int, 5>{});
    case 6: return f(std::integral_constant<int, 6>{});
    case 7: return f(std::integral_constant<int, 7>{});
    default: return f(std::integral_constant<int, 8>{});
  }
}

}  // namespace omniloc::kernels::linear_rows_detail
