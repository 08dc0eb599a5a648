// The two GEMV kernels of gemv.h written once against a thin vector wrapper V (gemv_avx2.cpp and
// gemv_avx512.cpp each define one and instantiate these templates; every template depends on V, so the two
// instantiations are distinct symbols the linker cannot mix up).
//
// V provides: type, mask, kWidth, zero, load, load_masked(p, mask) (masked-off lanes read as 0 and never fault),
// tail_mask(n) (the first n < kWidth lanes), set1, fmadd(a, b, c) = a*b+c, add, reduce_add, store,
// store_masked(p, mask, v).
#pragma once

#include <cstdint>

namespace omniloc::kernels::gemv_simd {

// R rows at a time, two accumulators per row: 2R independent FMA chains (8 for R = 4, enough to cover two FMA
// pipes of 4-cycle latency) and one load of x shared by R rows.
// `next` (null for the last rows): the R rows that come after, whose lines are prefetched as these are read. The
// hardware prefetcher alone keeps too few lines in flight for a matrix streamed once from memory (a read-only
// test loop over 54.5 MB on two cores: 57 GB/s without, 80 with a software prefetch a row ahead).
template <class V, int R>
void dot_rows(const float* rows, int64_t ld, const float* x, int64_t k, float* out, const float* next) {
  using T = typename V::type;
  constexpr int64_t W = V::kWidth;
  constexpr int64_t kLineFloats = 16;
  T acc[R][2];
#pragma GCC unroll 4
  for (int i = 0; i < R; ++i) acc[i][0] = acc[i][1] = V::zero();
  int64_t p = 0;
  for (; p + 2 * W <= k; p += 2 * W) {
    if (next)
#pragma GCC unroll 4
      for (int i = 0; i < R; ++i)
        for (int64_t l = 0; l < 2 * W; l += kLineFloats)
          __builtin_prefetch(next + i * ld + p + l, 0, 0);  // read, non-temporal
    const T x0 = V::load(x + p), x1 = V::load(x + p + W);
#pragma GCC unroll 4
    for (int i = 0; i < R; ++i) {
      acc[i][0] = V::fmadd(V::load(rows + i * ld + p), x0, acc[i][0]);
      acc[i][1] = V::fmadd(V::load(rows + i * ld + p + W), x1, acc[i][1]);
    }
  }
  if (p + W <= k) {
    const T x0 = V::load(x + p);
#pragma GCC unroll 4
    for (int i = 0; i < R; ++i) acc[i][0] = V::fmadd(V::load(rows + i * ld + p), x0, acc[i][0]);
    p += W;
  }
  if (p < k) {
    const auto m = V::tail_mask(k - p);
    const T x0 = V::load_masked(x + p, m);
#pragma GCC unroll 4
    for (int i = 0; i < R; ++i) acc[i][1] = V::fmadd(V::load_masked(rows + i * ld + p, m), x0, acc[i][1]);
  }
#pragma GCC unroll 4
  for (int i = 0; i < R; ++i) out[i] = V::reduce_add(V::add(acc[i][0], acc[i][1]));
}

template <class V>
void dot(const float* rows, int64_t ld, int64_t count, const float* x, int64_t k, float* out) {
  int64_t r = 0;
  for (; r + 4 <= count; r += 4)
    dot_rows<V, 4>(rows + r * ld, ld, x, k, out + r, r + 8 <= count ? rows + (r + 4) * ld : nullptr);
  for (; r < count; ++r) dot_rows<V, 1>(rows + r * ld, ld, x, k, out + r, nullptr);
}

// out += sum over the R rows of x[p] * mat[p * ld + j], j < count: the block of outputs stays in L1 while R rows
// stream past it, each read contiguously (reading narrow column strips of many rows instead defeats the
// hardware prefetchers: measured 2x slower at 1 x 9216 x 4096). Full vectors, then a masked tail.
template <class V, int R>
void axpy_rows(const float* mat, int64_t ld, int64_t count, const float* x, float* out) {
  using T = typename V::type;
  constexpr int64_t W = V::kWidth;
  T xr[R];
  const float* row[R];
#pragma GCC unroll 4
  for (int r = 0; r < R; ++r) {
    xr[r] = V::set1(x[r]);
    row[r] = mat + r * ld;
  }
  int64_t j = 0;
  for (; j + W <= count; j += W) {
    T acc = V::load(out + j);
#pragma GCC unroll 4
    for (int r = 0; r < R; ++r) acc = V::fmadd(V::load(row[r] + j), xr[r], acc);
    V::store(out + j, acc);
  }
  if (j < count) {
    const auto m = V::tail_mask(count - j);
    T acc = V::load_masked(out + j, m);
#pragma GCC unroll 4
    for (int r = 0; r < R; ++r) acc = V::fmadd(V::load_masked(row[r] + j, m), xr[r], acc);
    V::store_masked(out + j, m, acc);
  }
}

template <class V>
void axpy(const float* mat, int64_t ld, int64_t count, const float* x, int64_t k, float* out) {
  for (int64_t j = 0; j < count; ++j) out[j] = 0.0f;
  int64_t p = 0;
  for (; p + 4 <= k; p += 4) axpy_rows<V, 4>(mat + p * ld, ld, count, x + p, out);
  for (; p < k; ++p) axpy_rows<V, 1>(mat + p * ld, ld, count, x + p, out);
}

// out[i] += sum_p panel[p * mr + i] * x[p], i < mr: one row panel of a packed A (gemm.h's layout, kc x mr, the
// mr rows of a K step contiguous). mr is below or near one vector (AVX-512's 14, AVX2's 6), so the panel is
// one column of vectors; four accumulators over p % 4 hide the FMA latency, a masked load covers the rows past a
// whole vector (the next K step's first rows, or the panel's end: never read past it).
template <class V>
void panel(const float* a, int64_t mr, const float* x, int64_t kc, float* out) {
  using T = typename V::type;
  constexpr int64_t W = V::kWidth;
  for (int64_t j = 0; j < mr; j += W) {
    const int64_t n = mr - j < W ? mr - j : W;
    const auto m = V::tail_mask(n);
    const auto load = [&](const float* q) { return n == W ? V::load(q) : V::load_masked(q, m); };
    T acc[4] = {V::zero(), V::zero(), V::zero(), V::zero()};
    int64_t p = 0;
    for (; p + 4 <= kc; p += 4) {
#pragma GCC unroll 4
      for (int u = 0; u < 4; ++u) acc[u] = V::fmadd(load(a + (p + u) * mr + j), V::set1(x[p + u]), acc[u]);
    }
    for (; p < kc; ++p) acc[0] = V::fmadd(load(a + p * mr + j), V::set1(x[p]), acc[0]);
    const T sum = V::add(V::add(acc[0], acc[1]), V::add(acc[2], acc[3]));
    if (n == W) V::store(out + j, V::add(V::load(out + j), sum));
    else V::store_masked(out + j, m, V::add(V::load_masked(out + j, m), sum));
  }
}

}  // namespace omniloc::kernels::gemv_simd
