// The pooling fast-path bodies of pool_fast.h written once against a thin vector wrapper V (pool_fast_avx2.cpp
// and pool_fast_avx512.cpp each define one and instantiate these templates; each depends on V, so the two
// instantiations are distinct symbols).
//
// V provides: type, kWidth, load, store, set1, zero, add, reduce_add, max_step(best, v) (lane-wise
// pool_detail::max_step), and evens(p) = {p[0], p[2], ..., p[2 * kWidth - 2]}.
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>

#include "engine/kernels/pool.h"

namespace omniloc::kernels::pool_simd {

template <class V>
void row_max_stride1(const float* row, int kw, int64_t n, float* out) {
  constexpr int64_t W = V::kWidth;
  for (int64_t o = 0; o < n; o += W) {
    typename V::type best = V::load(row + o);  // the first element of the window, as the reference
    for (int j = 1; j < kw; ++j) best = V::max_step(best, V::load(row + o + j));
    V::store(out + o, best);
  }
}

// Output o reads row[2o + j]: for each j, the even lanes of the 2W values starting at row + 2 o0 + j.
template <class V>
void row_max_stride2(const float* row, int kw, int64_t n, float* out) {
  constexpr int64_t W = V::kWidth;
  for (int64_t o = 0; o < n; o += W) {
    const float* base = row + 2 * o;
    typename V::type best = V::evens(base);
    for (int j = 1; j < kw; ++j) best = V::max_step(best, V::evens(base + j));
    V::store(out + o, best);
  }
}

// One plane of max_pool2d_forward_fast for stride_w 1 or 2, the driver's separable algorithm with every step
// inlined (through per-row calls and library copies, ~90 a plane, AlexNet's first pool took 97 us on one core).
// scratch holds padded_len floats (one input row between -inf padding; padded_len a multiple of the width, at
// least the driver's bound), then in_h rows of `width` horizontal maxima. Every window holds at least one input
// row (PyTorch's padding is at most half the kernel), so the vertical pass starts from its first.
template <class V>
void max_pool_plane(const PoolGeometry& g, const float* in, float* out, int64_t width, int64_t padded_len,
                    float* scratch) {
  constexpr int64_t W = V::kWidth;
  float* padded = scratch;
  float* maxima = scratch + padded_len;
  const int64_t copy = std::min(g.in_w, padded_len - g.pad_w);
  for (int64_t i = 0; i < padded_len; ++i) padded[i] = -std::numeric_limits<float>::infinity();
  // Without horizontal padding, and when every window ends inside the row (not so in ceil mode), a row is read in
  // place while the furthest vector read (past out_w: those lanes are dropped) stays inside the plane; copying it
  // first made each read wait on the copy's stores (AlexNet's first pool 97 -> 40 us on one core).
  const bool in_place = g.pad_w == 0 && (g.out_w - 1) * g.stride_w + g.kernel_w <= g.in_w;
  const int64_t reach = g.stride_w * width + g.kernel_w;
  for (int64_t ih = 0; ih < g.in_h; ++ih) {
    const float* src = in + ih * g.in_w;
    const float* row = src;
    if (!in_place || ih * g.in_w + reach > g.in_h * g.in_w) {
      float* dst = padded + g.pad_w;
      int64_t k = 0;
      for (; k + W <= copy; k += W) V::store(dst + k, V::load(src + k));
      for (; k < copy; ++k) dst[k] = src[k];
      row = padded;
    }
    if (g.stride_w == 1) row_max_stride1<V>(row, static_cast<int>(g.kernel_w), width, maxima + ih * width);
    else row_max_stride2<V>(row, static_cast<int>(g.kernel_w), width, maxima + ih * width);
  }
  alignas(64) float last[W];
  for (int64_t oh = 0; oh < g.out_h; ++oh) {
    const int64_t h0 = oh * g.stride_h - g.pad_h;
    const int64_t first = std::max<int64_t>(h0, 0), end = std::min(h0 + g.kernel_h, g.in_h);
    float* dst = out + oh * g.out_w;
    for (int64_t o = 0; o < width; o += W) {
      // The reference starts from -inf; max_step(-inf, v) is v for every v, so the first row's maxima can start.
      typename V::type best = V::load(maxima + first * width + o);
      for (int64_t ih = first + 1; ih < end; ++ih) best = V::max_step(best, V::load(maxima + ih * width + o));
      if (o + W <= g.out_w) {
        V::store(dst + o, best);
      } else {
        V::store(last, best);
        for (int64_t i = 0; o + i < g.out_w; ++i) dst[o + i] = last[i];
      }
    }
  }
}

template <class V>
void accumulate_max(float* acc, const float* row, int64_t n) {
  constexpr int64_t W = V::kWidth;
  for (int64_t i = 0; i < n; i += W) V::store(acc + i, V::max_step(V::load(acc + i), V::load(row + i)));
}

// Each lane one window, its taps in the reference's row-major order: the first taken as it is, then each replaces
// best when greater or NaN (V::replaces), its flat index riding along.
template <class V>
void max_argmax_run(const PoolGeometry& g, const float* in, int64_t oh, int64_t ow0, int64_t ow1, float* y,
                    int32_t* argmax) {
  constexpr int64_t W = V::kWidth;
  const int64_t h0 = oh * g.stride_h - g.pad_h;
  for (int64_t o = ow0; o < ow1; o += W) {
    const int64_t w0 = o * g.stride_w - g.pad_w;
    typename V::type best = g.stride_w == 1 ? V::load(in + h0 * g.in_w + w0) : V::evens(in + h0 * g.in_w + w0);
    typename V::itype best_i = V::lane_index(h0 * g.in_w + w0, g.stride_w);
    for (int64_t kh = 0; kh < g.kernel_h; ++kh)
      for (int64_t kw = kh == 0 ? 1 : 0; kw < g.kernel_w; ++kw) {
        const int64_t pos = (h0 + kh) * g.in_w + w0 + kw;
        const typename V::type v = g.stride_w == 1 ? V::load(in + pos) : V::evens(in + pos);
        const auto take = V::replaces(best, v);
        best = V::pick(take, v, best);
        best_i = V::pick_index(take, V::lane_index(pos, g.stride_w), best_i);
      }
    V::store(y + o, best);
    V::store_index(argmax + o, best_i);
  }
}

// Four accumulators: four independent add chains, and a pairwise-like split of the rounding error.
template <class V>
float plane_sum(const float* x, int64_t n, int64_t* done) {
  constexpr int64_t W = V::kWidth;
  typename V::type s0 = V::zero(), s1 = V::zero(), s2 = V::zero(), s3 = V::zero();
  int64_t i = 0;
  for (; i + 4 * W <= n; i += 4 * W) {
    s0 = V::add(s0, V::load(x + i));
    s1 = V::add(s1, V::load(x + i + W));
    s2 = V::add(s2, V::load(x + i + 2 * W));
    s3 = V::add(s3, V::load(x + i + 3 * W));
  }
  for (; i + W <= n; i += W) s0 = V::add(s0, V::load(x + i));
  *done = i;
  return V::reduce_add(V::add(V::add(s0, s1), V::add(s2, s3)));
}

}  // namespace omniloc::kernels::pool_simd
