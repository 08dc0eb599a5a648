// The direct pointwise kernel (conv2d_pointwise.h), written once against a thin vector type V and instantiated
// per ISA in conv2d_pointwise.cpp, _avx2.cpp and _avx512.cpp (each V in its TU's anonymous namespace, so the
// linker cannot merge an AVX-512 instantiation into another ISA's code; no std:: templates here for the same
// reason). V provides width, reg, zero, set1, loadu, storeu, fmadd, add, mul, div, max, min, and the register
// tile pointwise_rows x pointwise_vectors (its accumulators plus one vector per column and a broadcast must fit
// the register file).
#pragma once

#include <omp.h>

#include <cstdint>
#include <stdexcept>

#include "engine/balanced_range.h"
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/conv2d_pointwise_activation.h"

namespace omniloc::kernels::pointwise_detail {

// One image's problem: x [K, ldx], y and residual [M, ldy].
struct Plane {
  int64_t k, ldx, ldy;
  const float* x;
  const float* w;
  const float* bias;
  const float* residual;
  float* y;
  ConvActivation act;
};

// Output channels i0 .. i0 + MR - 1, pixels j0 .. j0 + NV * width - 1: acc = bias + sum_p w[i][p] * x[p][j],
// summed in p order (exact on small integers, as the reference). `cols` < NV * width only when NV == 1: the
// live pixels of a partial last vector, whose x columns the caller copied to a zero-padded [K, width] buffer
// (xp, ldx = width) and whose outputs go through a buffer here.
template <class V, int MR, int NV>
inline void tile(const Plane& pl, const float* xp, int64_t ldx, int64_t i0, int64_t j0, int64_t cols) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  R acc[MR][NV];
#pragma GCC unroll 8
  for (int r = 0; r < MR; ++r) {
    const R b = pl.bias ? V::set1(pl.bias[i0 + r]) : V::zero();
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[r][v] = b;
  }
  const float* w = pl.w + i0 * pl.k;
  for (int64_t p = 0; p < pl.k; ++p) {
    R x[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) x[v] = V::loadu(xp + p * ldx + v * W);
#pragma GCC unroll 8
    for (int r = 0; r < MR; ++r) {
      const R wv = V::set1(w[r * pl.k + p]);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[r][v] = V::fmadd(wv, x[v], acc[r][v]);
    }
  }
  if (cols == NV * W) {
    conv_activation_detail::with_activation(pl.act, [&](auto act) {
      constexpr ConvActivation A = decltype(act)::value;
#pragma GCC unroll 8
      for (int r = 0; r < MR; ++r) {
        float* out = pl.y + (i0 + r) * pl.ldy + j0;
        const float* res = pl.residual ? pl.residual + (i0 + r) * pl.ldy + j0 : nullptr;
#pragma GCC unroll 4
        for (int v = 0; v < NV; ++v) {
          R o = acc[r][v];
          if (res) o = V::add(o, V::loadu(res + v * W));
          V::storeu(out + v * W, conv_activation_detail::apply_static<V, A>(o));
        }
      }
    });
    return;
  }
  for (int r = 0; r < MR; ++r) {
    float* out = pl.y + (i0 + r) * pl.ldy + j0;
    const float* res = pl.residual ? pl.residual + (i0 + r) * pl.ldy + j0 : nullptr;
    alignas(64) float buf[W];
    V::storeu(buf, acc[r][0]);
    for (int64_t j = 0; j < cols; ++j)
      out[j] = conv_activation_detail::apply_one(pl.act, res ? buf[j] + res[j] : buf[j]);
  }
}

// Every output channel of `blocks` consecutive blocks of NV vectors of pixels from j0 (x columns from xp, rows
// ldx apart), in tiles of V::pointwise_rows channels (the last one shorter). Row tiles outside, blocks inside:
// the blocks' x columns stay in L1 while one row tile's outputs are written as a few long runs, not one short
// run in each of Cout output planes.
template <class V, int NV, int MR>
inline void row_tile_over_blocks(const Plane& pl, const float* xp, int64_t ldx, int64_t i, int64_t j0,
                                 int64_t blocks, int64_t cols) {
  constexpr int64_t B = NV * V::width;
  for (int64_t b = 0; b < blocks; ++b) tile<V, MR, NV>(pl, xp + b * B, ldx, i, j0 + b * B, cols);
}

// Output channels i_begin .. i_end - 1 (i_begin a multiple of V::pointwise_rows) of `blocks` consecutive blocks
// of NV vectors of pixels from j0 (x columns from xp, rows ldx apart), in tiles of V::pointwise_rows channels
// (the last one shorter).
template <class V, int NV>
inline void column_blocks(const Plane& pl, int64_t i_begin, int64_t i_end, const float* xp, int64_t ldx, int64_t j0,
                          int64_t blocks, int64_t cols) {
  constexpr int MR = V::pointwise_rows;
  int64_t i = i_begin;
  for (; i + MR <= i_end; i += MR) row_tile_over_blocks<V, NV, MR>(pl, xp, ldx, i, j0, blocks, cols);
  const int64_t rest = i_end - i;
  // MR <= 8 for every V: the leftover rows as one shorter tile.
  if constexpr (MR > 1) if (rest == 1) row_tile_over_blocks<V, NV, 1>(pl, xp, ldx, i, j0, blocks, cols);
  if constexpr (MR > 2) if (rest == 2) row_tile_over_blocks<V, NV, 2>(pl, xp, ldx, i, j0, blocks, cols);
  if constexpr (MR > 3) if (rest == 3) row_tile_over_blocks<V, NV, 3>(pl, xp, ldx, i, j0, blocks, cols);
  if constexpr (MR > 4) if (rest == 4) row_tile_over_blocks<V, NV, 4>(pl, xp, ldx, i, j0, blocks, cols);
  if constexpr (MR > 5) if (rest == 5) row_tile_over_blocks<V, NV, 5>(pl, xp, ldx, i, j0, blocks, cols);
  if constexpr (MR > 6) if (rest == 6) row_tile_over_blocks<V, NV, 6>(pl, xp, ldx, i, j0, blocks, cols);
  if constexpr (MR > 7) if (rest == 7) row_tile_over_blocks<V, NV, 7>(pl, xp, ldx, i, j0, blocks, cols);
}

// Output channels i_begin .. i_end - 1 of a plane's pixels from j0 on that do not fill a block of NV vectors:
// `single` whole vectors (x columns from pl.x, rows pl.ldx apart), then the last `tail` (< width) pixels, whose
// x columns are copied to xbuf ([K, width], zero-padded) first.
template <class V>
inline void column_rest(const Plane& pl, int64_t i_begin, int64_t i_end, int64_t j0, int64_t single, int64_t tail,
                        float* xbuf) {
  constexpr int64_t W = V::width;
  if (single > 0) column_blocks<V, 1>(pl, i_begin, i_end, pl.x + j0, pl.ldx, j0, single, W);
  if (tail > 0) {
    const int64_t jt = j0 + single * W;
    for (int64_t p = 0; p < pl.k; ++p)
      for (int64_t j = 0; j < W; ++j) xbuf[p * W + j] = j < tail ? pl.x[p * pl.ldx + jt + j] : 0.0f;
    column_blocks<V, 1>(pl, i_begin, i_end, xbuf, W, jt, 1, tail);
  }
}

// How many floats of x columns one work item keeps in L1 (K x its pixels).
constexpr int64_t kChunkFloats = 4096;

// The kernel runs any K up to this (its partial-vector buffer is on the stack); pointwise_direct_pays() decides
// where it is used.
constexpr int64_t kMaxK = 512;

constexpr int64_t kParallelMinMacs = int64_t(1) << 20;

template <class V>
void forward(const PointwiseDirectArgs& a) {
  constexpr int NV = V::pointwise_vectors;
  constexpr int64_t W = V::width, BLOCK = NV * W;
  const int64_t n_px = a.pixels, k = a.in_channels, m = a.out_channels;
  const int64_t full_blocks = n_px / BLOCK, single = (n_px - full_blocks * BLOCK) / W;
  const int64_t tail = n_px - full_blocks * BLOCK - single * W;
  // Work items per image: chunks of full blocks (kChunkFloats of x each), then the single vectors, then the
  // partial one.
  const int64_t chunk = kChunkFloats / (k * BLOCK) > 1 ? kChunkFloats / (k * BLOCK) : 1;
  const int64_t chunks = (full_blocks + chunk - 1) / chunk;
  const int64_t per_image = chunks + (single + (tail > 0 ? 1 : 0) > 0 ? 1 : 0);
  if (k > kMaxK) throw std::invalid_argument("pointwise_direct: more than 512 input channels");
  const int64_t pixel_items = a.batch * per_image;
  const int threads = omp_in_parallel() || a.batch * m * k * n_px < kParallelMinMacs ? 1 : omp_get_max_threads();
  // Too few pixel items to share evenly (a 4x16 map is a single block of 64 pixels on AVX-512): the output
  // channels are cut into groups too, each a whole number of row tiles, so that every thread gets the same
  // number of items. Each thread then writes its own channels of the whole map, which is also how the
  // depthwise convolution after an expansion splits its work.
  int64_t groups = 1;
  if (threads > 1 && pixel_items < 4 * threads) {
    int64_t a_ = pixel_items, b_ = threads;
    while (b_ != 0) {
      const int64_t r = a_ % b_;
      a_ = b_;
      b_ = r;
    }
    groups = threads / a_;  // threads / gcd(pixel_items, threads), by hand: no std:: templates here (top)
    const int64_t max_groups = m / (2 * V::pointwise_rows);
    if (groups > max_groups) groups = max_groups > 1 ? max_groups : 1;
  }
  const int64_t group_rows = ((m + groups - 1) / groups + V::pointwise_rows - 1) / V::pointwise_rows *
                             V::pointwise_rows;
  auto run = [&](int64_t item, float* xbuf) {
    const int64_t pixel_item = item / groups, grp = item % groups;
    const int64_t i_begin = grp * group_rows, i_end = i_begin + group_rows < m ? i_begin + group_rows : m;
    if (i_begin >= m) return;
    const int64_t n = pixel_item / per_image, c = pixel_item % per_image;
    const Plane pl{k, n_px, n_px, a.x + n * k * n_px, a.w, a.bias,
                   a.residual ? a.residual + n * m * n_px : nullptr, a.y + n * m * n_px, a.activation};
    if (c < chunks) {
      const int64_t b0 = c * chunk, blocks = full_blocks - b0 < chunk ? full_blocks - b0 : chunk;
      column_blocks<V, NV>(pl, i_begin, i_end, pl.x + b0 * BLOCK, n_px, b0 * BLOCK, blocks, BLOCK);
      return;
    }
    column_rest<V>(pl, i_begin, i_end, full_blocks * BLOCK, single, tail, xbuf);
  };
  const int64_t items = pixel_items * groups;
  if (threads == 1 || items < 2) {
    alignas(64) float xbuf[kMaxK * W];
    for (int64_t i = 0; i < items; ++i) run(i, xbuf);
    return;
  }
  BalancedRange range(items, threads);
#pragma omp parallel num_threads(threads)
  {
    alignas(64) float xbuf[kMaxK * W];
    range.run(omp_get_thread_num(), [&](int64_t i) { run(i, xbuf); });
  }
}

}  // namespace omniloc::kernels::pointwise_detail
