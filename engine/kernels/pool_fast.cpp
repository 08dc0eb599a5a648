// Dispatch, padding and threading of the pooling fast paths (pool_fast.h); the scalar ISA runs the same
// separable algorithm with plain loops.
#include "engine/kernels/pool_fast.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {

using pool_detail::kVectorFloats;
using pool_detail::PoolKernels;

// The reference's step: v replaces best when greater or NaN (a NaN best is only replaced by another NaN).
inline float max_step(float best, float v) { return (v > best || std::isnan(v)) ? v : best; }

const PoolKernels* kernels_for(Isa isa) {
  switch (isa) {
    case Isa::Avx512: return &pool_detail::avx512_pool_kernels();
    case Isa::Avx2: return &pool_detail::avx2_pool_kernels();
    case Isa::Scalar: break;
  }
  return nullptr;
}

int64_t round_up(int64_t x, int64_t to) { return (x + to - 1) / to * to; }

// Per-thread rows, reused across planes and calls.
struct MaxPoolScratch {
  std::vector<float> padded;    // one input row with -inf padding on both sides
  std::vector<float> row_maxima;  // [in_h, out_w rounded up]: each input row's horizontal window maxima
  std::vector<float> out_row;   // one output row, rounded up
};

// The planes the vector plane (pool_simd.h) does not take: the scalar ISA, and strides other than 1 and 2 (rows
// in plain loops, the vertical step vectorised when kern is set).
void max_pool_plane(const PoolGeometry& g, const PoolKernels* kern, const float* in, float* out, MaxPoolScratch& s) {
  const float neg_inf = -std::numeric_limits<float>::infinity();
  const int64_t width = round_up(g.out_w, kVectorFloats);  // outputs computed per row, past out_w into slack
  // Output ow reads padded[ow * stride_w + j], j < kernel_w.
  const int64_t padded_len = (width - 1) * g.stride_w + g.kernel_w + 2 * kVectorFloats;
  s.padded.assign(static_cast<size_t>(padded_len), neg_inf);
  s.row_maxima.resize(static_cast<size_t>(g.in_h * width));
  s.out_row.resize(static_cast<size_t>(width));
  const int64_t copy = std::min(g.in_w, padded_len - g.pad_w);
  for (int64_t ih = 0; ih < g.in_h; ++ih) {
    std::copy(in + ih * g.in_w, in + ih * g.in_w + copy, s.padded.begin() + g.pad_w);
    float* maxima = s.row_maxima.data() + ih * width;
    const float* row = s.padded.data();
    for (int64_t ow = 0; ow < g.out_w; ++ow) {
      float best = neg_inf;
      for (int64_t j = 0; j < g.kernel_w; ++j) best = max_step(best, row[ow * g.stride_w + j]);
      maxima[ow] = best;
    }
  }
  for (int64_t oh = 0; oh < g.out_h; ++oh) {
    const int64_t h0 = oh * g.stride_h - g.pad_h;
    const int64_t first = std::max<int64_t>(h0, 0), last = std::min(h0 + g.kernel_h, g.in_h);
    float* acc = s.out_row.data();
    std::fill(acc, acc + width, neg_inf);
    for (int64_t ih = first; ih < last; ++ih) {
      const float* maxima = s.row_maxima.data() + ih * width;
      if (kern) {
        kern->accumulate_max(acc, maxima, width);
      } else {
        for (int64_t ow = 0; ow < g.out_w; ++ow) acc[ow] = max_step(acc[ow], maxima[ow]);
      }
    }
    std::copy(acc, acc + g.out_w, out + oh * g.out_w);
  }
}

}  // namespace

void max_pool2d_forward_fast(const PoolGeometry& g, const float* x, float* y) {
  const PoolKernels* kern = kernels_for(active_isa());
  const int64_t in_plane = g.in_h * g.in_w, out_plane = g.out_h * g.out_w;
  const bool parallel = !omp_in_parallel() && num_threads() > 1 && g.planes * out_plane > (1 << 14);
  // The vector plane (stride_w 1 or 2) works in one flat scratch: a padded row (max_pool_plane's bound above,
  // rounded up to whole vectors) and the plane's rows of horizontal maxima.
  const bool vector_plane = kern && (g.stride_w == 1 || g.stride_w == 2);
  const int64_t width = round_up(g.out_w, kVectorFloats);
  const int64_t padded_len = round_up((width - 1) * g.stride_w + g.kernel_w + 2 * kVectorFloats, kVectorFloats);
#pragma omp parallel num_threads(num_threads()) if (parallel)
  {
    // Per thread and kept across calls (they only grow), so a warm inference allocates nothing here.
    static thread_local MaxPoolScratch scratch;
    static thread_local ScratchBuffer flat;
    float* rows = vector_plane ? flat.get(padded_len + g.in_h * width) : nullptr;
#pragma omp for schedule(static)
    for (int64_t p = 0; p < g.planes; ++p) {
      if (vector_plane) kern->max_pool_plane(g, x + p * in_plane, y + p * out_plane, width, padded_len, rows);
      else max_pool_plane(g, kern, x + p * in_plane, y + p * out_plane, scratch);
    }
  }
}

// Rows whose windows lie inside the plane run their inside columns in whole kVectorFloats runs on the vector
// kernel; every other output (padding in its window, the run's tail) through the reference's window loop.
void max_pool2d_forward_argmax_fast(const PoolGeometry& g, const float* x, float* y, int32_t* argmax) {
  const PoolKernels* kern = kernels_for(active_isa());
  if (!kern || (g.stride_w != 1 && g.stride_w != 2)) return max_pool2d_forward(g, x, y, argmax);
  const int64_t in_plane = g.in_h * g.in_w, out_plane = g.out_h * g.out_w;
  // Columns whose windows start at or after column 0 and end inside the row.
  const int64_t col_begin = std::min(g.out_w, (g.pad_w + g.stride_w - 1) / g.stride_w);
  const int64_t col_end = g.in_w < g.kernel_w - g.pad_w
                              ? 0
                              : std::min(g.out_w, (g.in_w - g.kernel_w + g.pad_w) / g.stride_w + 1);
  const bool parallel = !omp_in_parallel() && num_threads() > 1 && g.planes * out_plane > (1 << 14);
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (parallel)
  for (int64_t p = 0; p < g.planes; ++p) {
    const float* in = x + p * in_plane;
    float* yp = y + p * out_plane;
    int32_t* ap = argmax + p * out_plane;
    for (int64_t oh = 0; oh < g.out_h; ++oh) {
      const int64_t h0 = oh * g.stride_h - g.pad_h;
      int64_t run_end = col_begin;
      if (h0 >= 0 && h0 + g.kernel_h <= g.in_h && col_end > col_begin) {
        run_end = col_begin + (col_end - col_begin) / kVectorFloats * kVectorFloats;
        // The furthest read of a run ending at e: its last window's last element, one more for stride 2's pairs.
        auto last_read = [&](int64_t e) {
          return (h0 + g.kernel_h - 1) * g.in_w + (e - 1) * g.stride_w - g.pad_w + g.kernel_w - 1 + (g.stride_w - 1);
        };
        while (run_end > col_begin && last_read(run_end) >= in_plane) run_end -= kVectorFloats;
        if (run_end > col_begin)
          kern->max_argmax_run(g, in, oh, col_begin, run_end, yp + oh * g.out_w, ap + oh * g.out_w);
      }
      for (int64_t ow = 0; ow < g.out_w; ++ow) {
        if (ow == col_begin && run_end > col_begin) ow = run_end;
        if (ow >= g.out_w) break;
        max_pool_window(g, in, oh, ow, &yp[oh * g.out_w + ow], &ap[oh * g.out_w + ow]);
      }
    }
  }
}

void global_avg_pool2d_fast(const PoolGeometry& g, const float* x, float* y) {
  if (g.out_h != 1 || g.out_w != 1)
    throw std::invalid_argument("global_avg_pool2d_fast: output must be 1x1, got " + std::to_string(g.out_h) + "x" +
                                std::to_string(g.out_w));
  const PoolKernels* kern = kernels_for(active_isa());
  const int64_t n = g.in_h * g.in_w;
  const bool parallel = !omp_in_parallel() && num_threads() > 1 && g.planes * n > (1 << 15);
  auto plane_mean = [&](int64_t p) {
    const float* in = x + p * n;
    int64_t done = 0;
    float sum = kern ? kern->plane_sum(in, n, &done) : 0.0f;
    for (int64_t i = done; i < n; ++i) sum += in[i];
    y[p] = sum / static_cast<float>(n);
  };
  if (!parallel) {  // no one-thread region (~1 us each; MobileNetV3-L has nine of these pools)
    for (int64_t p = 0; p < g.planes; ++p) plane_mean(p);
    return;
  }
#pragma omp parallel for schedule(static) num_threads(num_threads())
  for (int64_t p = 0; p < g.planes; ++p) plane_mean(p);
}

}  // namespace omniloc::kernels
