// The pooling fast-path bodies of pool_fast.h written once against a thin vector wrapper V (pool_fast_avx2.cpp
// and pool_fast_avx512.cpp each define one and instantiate these templates; each depends on V, so the two
// instantiations are distinct symbols).
//
// V provides: type, kWidth, load, store, set1, zero, add, reduce_add, max_step(best, v) (lane-wise
// pool_detail::max_step), and evens(p) = {p[0], p[2], ..., p[2 * kWidth - 2]}.
#pragma once

#include <cstdint>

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

template <class V>
void accumulate_max(float* acc, const float* row, int64_t n) {
  constexpr int64_t W = V::kWidth;
  for (int64_t i = 0; i < n; i += W) V::store(acc + i, V::max_step(V::load(acc + i), V::load(row + i)));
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
