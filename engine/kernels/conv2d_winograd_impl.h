// The Winograd F(2x2, 3x3) and F(4x4, 3x3) input and output transforms as plain loops over a row of tiles, written so the
// compiler vectorises them along the tiles with each ISA's flags (conv2d_winograd.cpp, _avx2.cpp,
// _avx512.cpp include this once each, inside their own namespace). Tile (ty, tx) covers outputs
// [2ty, 2ty + 2) x [2tx, 2tx + 2) and reads inputs [2ty - pad_h, 2ty - pad_h + 4) x [2tx - pad_w, ...).
//
//   B^T = [1  0 -1  0]      A^T = [1  1  1  0]
//         [0  1  1  0]            [0  1 -1 -1]
//         [0 -1  1  0]
//         [0  1  0 -1]
#pragma once

#include <immintrin.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

#include "engine/kernels/conv2d_winograd.h"

// The anonymous namespace gives each including translation unit (one per ISA) its own copy: the same inline
// function compiled with different flags must not be merged by the linker.
namespace omniloc::kernels::winograd_detail {
namespace {

// Input row iy of the plane, zero-padded and split into `phases` column phases of n floats each, phase p at
// out + p n: padded column q (input column q - pad_w) is out[(q % phases) n + q / phases]. Every transform reads
// its blocks' columns so: F(2x2, 3x3) tile tx at even[tx], odd[tx], even[tx + 1], odd[tx + 1] (phases 2);
// F(4x4, 3x3) at phases 0..3 of tx and 0, 1 of tx + 1 (phases 4); F(2x2, 5x5) at even, odd of tx .. tx + 2.
void split_padded_row(const WinogradBlock& b, const float* plane, int64_t iy, int phases, int64_t n, float* padded,
                      float* out) {
  const int64_t len = phases * n;
  if (iy < 0 || iy >= b.in_h) {
    std::memset(out, 0, sizeof(float) * len);
    return;
  }
  const float* row = plane + iy * b.in_w;
  const int64_t lead = std::min(b.pad_w, len), copy = std::clamp<int64_t>(b.in_w, 0, len - lead);
  std::memset(padded, 0, sizeof(float) * lead);
  std::memcpy(padded + lead, row, sizeof(float) * copy);
  std::memset(padded + lead + copy, 0, sizeof(float) * (len - lead - copy));
  for (int p = 0; p < phases; ++p) {
    float* __restrict dst = out + p * n;
    const float* __restrict src = padded + p;
    for (int64_t k = 0; k < n; ++k) dst[k] = src[phases * k];
  }
}

void input_transform(const WinogradBlock& b, const float* plane, float* v, int64_t xi_stride,
                            float* scratch) {
  const int64_t tw = b.tiles_w, half = tw + 1;
  float* padded = scratch;
  float* ev[4];
  float* od[4];
  for (int q = 0; q < 4; ++q) {
    ev[q] = scratch + 2 * half + 2 * q * half;
    od[q] = ev[q] + half;
  }
  for (int64_t r = 0; r < b.rows; ++r) {
    const int64_t ty = b.first_row + r;
    for (int q = 0; q < 4; ++q) split_padded_row(b, plane, 2 * ty - b.pad_h + q, 2, half, padded, ev[q]);
    float* __restrict out = v + r * tw;
    const float* __restrict e0 = ev[0];
    const float* __restrict e1 = ev[1];
    const float* __restrict e2 = ev[2];
    const float* __restrict e3 = ev[3];
    const float* __restrict o0 = od[0];
    const float* __restrict o1 = od[1];
    const float* __restrict o2 = od[2];
    const float* __restrict o3 = od[3];
#pragma omp simd
    for (int64_t tx = 0; tx < tw; ++tx) {
      // Columns s = 0..3 of the 4x4 patch: even[tx], odd[tx], even[tx + 1], odd[tx + 1] of each row q.
      // First B^T d (combining rows), then (.) B (combining columns).
      float t[4][4];
      const float d0[4] = {e0[tx], o0[tx], e0[tx + 1], o0[tx + 1]};
      const float d1[4] = {e1[tx], o1[tx], e1[tx + 1], o1[tx + 1]};
      const float d2[4] = {e2[tx], o2[tx], e2[tx + 1], o2[tx + 1]};
      const float d3[4] = {e3[tx], o3[tx], e3[tx + 1], o3[tx + 1]};
      for (int s = 0; s < 4; ++s) {
        t[0][s] = d0[s] - d2[s];
        t[1][s] = d1[s] + d2[s];
        t[2][s] = d2[s] - d1[s];
        t[3][s] = d1[s] - d3[s];
      }
      for (int i = 0; i < 4; ++i) {
        out[(4 * i + 0) * xi_stride + tx] = t[i][0] - t[i][2];
        out[(4 * i + 1) * xi_stride + tx] = t[i][1] + t[i][2];
        out[(4 * i + 2) * xi_stride + tx] = t[i][2] - t[i][1];
        out[(4 * i + 3) * xi_stride + tx] = t[i][1] - t[i][3];
      }
    }
  }
}

// One output row of either transform, its tiles' values already in order in `row`: out = act(row + bias +
// residual), residual may be null.
inline void store_output_row(const float* __restrict row, int64_t wo, float bias, const float* __restrict res,
                             bool relu, float* __restrict out) {
  if (res) {
    for (int64_t ox = 0; ox < wo; ++ox) out[ox] = (row[ox] + bias) + res[ox];
  } else {
    for (int64_t ox = 0; ox < wo; ++ox) out[ox] = row[ox] + bias;
  }
  if (relu)
    for (int64_t ox = 0; ox < wo; ++ox) out[ox] = out[ox] > 0.0f ? out[ox] : 0.0f;
}

void output_transform(const WinogradBlock& b, const float* m, int64_t xi_stride, float bias,
                             const float* residual_plane, bool relu, float* y_plane, float* scratch) {
  const int64_t tw = b.tiles_w;
  float* __restrict y00 = scratch;  // output (2ty + a, 2tx + c) of every tile of the row: y<a><c>[tx]
  float* __restrict y01 = y00 + tw;
  float* __restrict y10 = y01 + tw;
  float* __restrict y11 = y10 + tw;
  float* __restrict row = y11 + tw;  // one output row, 2 * tw wide, interleaved
  for (int64_t r = 0; r < b.rows; ++r) {
    const int64_t ty = b.first_row + r;
    const float* __restrict mr = m + r * tw;
#pragma omp simd
    for (int64_t tx = 0; tx < tw; ++tx) {
      float v[16];
      for (int xi = 0; xi < 16; ++xi) v[xi] = mr[xi * xi_stride + tx];
      // A^T m: rows combine, then (.) A: columns combine.
      float f0[4], f1[4];
      for (int j = 0; j < 4; ++j) {
        f0[j] = v[j] + v[4 + j] + v[8 + j];
        f1[j] = v[4 + j] - v[8 + j] - v[12 + j];
      }
      y00[tx] = f0[0] + f0[1] + f0[2];
      y01[tx] = f0[1] - f0[2] - f0[3];
      y10[tx] = f1[0] + f1[1] + f1[2];
      y11[tx] = f1[1] - f1[2] - f1[3];
    }
    for (int a = 0; a < 2; ++a) {
      const int64_t oy = 2 * ty + a;
      if (oy >= b.out_h) break;
      const float* __restrict ye = a == 0 ? y00 : y10;
      const float* __restrict yo = a == 0 ? y01 : y11;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        row[2 * tx] = ye[tx];
        row[2 * tx + 1] = yo[tx];
      }
      store_output_row(row, b.out_w, bias, residual_plane ? residual_plane + oy * b.out_w : nullptr, relu,
                       y_plane + oy * b.out_w);
    }
  }
}

// ---- F(4x4, 3x3) ----------------------------------------------------------------------------------------------
// Tile (ty, tx) covers outputs [4ty, 4ty + 4) x [4tx, 4tx + 4) and reads the 6x6 inputs from (4ty - pad_h,
// 4tx - pad_w); 36 positions xi = 6 i + j. The matrices (Lavin and Gray's, points 0, +-1, +-2, infinity):
//   B^T = [4  0 -5  0  1  0]     A^T = [1  1  1  1  1  0]
//         [0 -4 -4  1  1  0]           [0  1 -1  2 -2  0]
//         [0  4 -4 -1  1  0]           [0  1  1  4  4  0]
//         [0 -2 -1  2  1  0]           [0  1 -1  8 -8  1]
//         [0  2 -1 -2  1  0]
//         [0  4  0 -5  0  1]

// The six B^T combinations of six values (a row or a column of a patch) and the four A^T combinations, by
// value: inside the `omp simd` loops a local whose address escapes (an array passed by pointer) becomes a
// per-lane array in memory and the loop stays scalar.
struct Six {
  float v0, v1, v2, v3, v4, v5;
};
struct Four {
  float v0, v1, v2, v3;
};
inline Six bt6(float d0, float d1, float d2, float d3, float d4, float d5) {
  return {4.0f * d0 - 5.0f * d2 + d4,       -4.0f * d1 - 4.0f * d2 + d3 + d4, 4.0f * d1 - 4.0f * d2 - d3 + d4,
          -2.0f * d1 - d2 + 2.0f * d3 + d4, 2.0f * d1 - d2 - 2.0f * d3 + d4,  4.0f * d1 - 5.0f * d3 + d5};
}
inline Four at6(float m0, float m1, float m2, float m3, float m4, float m5) {
  return {m0 + m1 + m2 + m3 + m4, m1 - m2 + 2.0f * (m3 - m4), m1 + m2 + 4.0f * (m3 + m4),
          m1 - m2 + 8.0f * (m3 - m4) + m5};
}

// The second pass of both 6x6 input transforms: B^T (d B), the six rows of each column combined, from the
// first pass's rows tmp[(6 q + s) * tw + tx] into V_xi, xi = 6 i + s.
inline void bt_columns(const float* tmp, int64_t tw, float* out, int64_t xi_stride) {
  for (int s = 0; s < 6; ++s) {
    const float* __restrict t = tmp + s * tw;
    float* __restrict o = out;
#pragma omp simd
    for (int64_t tx = 0; tx < tw; ++tx) {
      const Six c = bt6(t[tx], t[6 * tw + tx], t[12 * tw + tx], t[18 * tw + tx], t[24 * tw + tx], t[30 * tw + tx]);
      o[s * xi_stride + tx] = c.v0, o[(6 + s) * xi_stride + tx] = c.v1;
      o[(12 + s) * xi_stride + tx] = c.v2, o[(18 + s) * xi_stride + tx] = c.v3;
      o[(24 + s) * xi_stride + tx] = c.v4, o[(30 + s) * xi_stride + tx] = c.v5;
    }
  }
}

// Both F(4x4) transforms run as two passes over the row of tiles, each a loop along the tiles with a handful
// of values live: all 36 values of a tile at once (as the F(2x2) transforms hold 16) do not fit the registers,
// and the compiler then leaves the loop scalar. The first pass's 6 x 6 (input) or 4 x 6 (output) intermediate
// rows go through `tmp`, tw floats each, which stays in L1.
void input_transform4(const WinogradBlock& b, const float* plane, float* v, int64_t xi_stride, float* scratch) {
  const int64_t tw = b.tiles_w, quarter = tw + 1;
  float* padded = scratch;
  float* rows = scratch + 4 * quarter;  // row q's phase p at rows + (4 q + p) * quarter
  float* tmp = rows + 24 * quarter;     // (d B)[q][s] of tile tx at tmp[(6 q + s) * tw + tx]
  for (int64_t r = 0; r < b.rows; ++r) {
    const int64_t ty = b.first_row + r;
    for (int q = 0; q < 6; ++q)
      split_padded_row(b, plane, 4 * ty - b.pad_h + q, 4, quarter, padded, rows + 4 * q * quarter);
    // d B: each input row's six columns (phase s % 4 at tx + s / 4) combined.
    for (int q = 0; q < 6; ++q) {
      const float* __restrict p0 = rows + 4 * q * quarter;
      const float* __restrict p1 = p0 + quarter;
      const float* __restrict p2 = p1 + quarter;
      const float* __restrict p3 = p2 + quarter;
      float* __restrict t = tmp + 6 * q * tw;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        const Six c = bt6(p0[tx], p1[tx], p2[tx], p3[tx], p0[tx + 1], p1[tx + 1]);
        t[tx] = c.v0, t[tw + tx] = c.v1, t[2 * tw + tx] = c.v2;
        t[3 * tw + tx] = c.v3, t[4 * tw + tx] = c.v4, t[5 * tw + tx] = c.v5;
      }
    }
    bt_columns(tmp, tw, v + r * tw, xi_stride);
  }
}

void output_transform4(const WinogradBlock& b, const float* m, int64_t xi_stride, float bias,
                       const float* residual_plane, bool relu, float* y_plane, float* scratch) {
  const int64_t tw = b.tiles_w;
  float* __restrict ys = scratch;              // output (4ty + a, 4tx + c) of tile tx at ys[(4 a + c) * tw + tx]
  float* __restrict row = scratch + 16 * tw;   // one output row, 4 * tw wide
  float* __restrict tmp = scratch + 20 * tw;   // (A^T m)[a][j] of tile tx at tmp[(6 a + j) * tw + tx]
  for (int64_t r = 0; r < b.rows; ++r) {
    const int64_t ty = b.first_row + r;
    const float* __restrict mr = m + r * tw;
    // A^T m: the six rows of each column j combined into four.
    for (int j = 0; j < 6; ++j) {
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        const Four c = at6(mr[j * xi_stride + tx], mr[(6 + j) * xi_stride + tx], mr[(12 + j) * xi_stride + tx],
                           mr[(18 + j) * xi_stride + tx], mr[(24 + j) * xi_stride + tx], mr[(30 + j) * xi_stride + tx]);
        tmp[j * tw + tx] = c.v0, tmp[(6 + j) * tw + tx] = c.v1;
        tmp[(12 + j) * tw + tx] = c.v2, tmp[(18 + j) * tw + tx] = c.v3;
      }
    }
    // (A^T m) A: each of the four rows' six columns combined into four outputs.
    for (int a = 0; a < 4; ++a) {
      const float* __restrict t = tmp + 6 * a * tw;
      float* __restrict ya = ys + 4 * a * tw;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        const Four o = at6(t[tx], t[tw + tx], t[2 * tw + tx], t[3 * tw + tx], t[4 * tw + tx], t[5 * tw + tx]);
        ya[tx] = o.v0, ya[tw + tx] = o.v1, ya[2 * tw + tx] = o.v2, ya[3 * tw + tx] = o.v3;
      }
    }
    for (int a = 0; a < 4; ++a) {
      const int64_t oy = 4 * ty + a;
      if (oy >= b.out_h) break;
      const float* __restrict ya = ys + 4 * a * tw;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        row[4 * tx] = ya[tx];
        row[4 * tx + 1] = ya[tw + tx];
        row[4 * tx + 2] = ya[2 * tw + tx];
        row[4 * tx + 3] = ya[3 * tw + tx];
      }
      store_output_row(row, b.out_w, bias, residual_plane ? residual_plane + oy * b.out_w : nullptr, relu,
                       y_plane + oy * b.out_w);
    }
  }
}

// ---- F(2x2, 5x5) ----------------------------------------------------------------------------------------------
// Tile (ty, tx) covers outputs [2ty, 2ty + 2) x [2tx, 2tx + 2) and reads the 6x6 inputs from (2ty - pad_h,
// 2tx - pad_w): the same six points as F(4x4, 3x3), so the same B^T; A^T = [1 1 1 1 1 0; 0 1 -1 2 -2 1].

inline float at6_first(float m0, float m1, float m2, float m3, float m4) { return m0 + m1 + m2 + m3 + m4; }
inline float at6_second(float m1, float m2, float m3, float m4, float m5) { return m1 - m2 + 2.0f * (m3 - m4) + m5; }

// Input row iy, zero-padded, split into even and odd padded columns (as F(2x2, 3x3)), but 2 tw + 4 wide: tile
// tx's six columns are even, odd at tx, tx + 1 and tx + 2.
void input_transform25(const WinogradBlock& b, const float* plane, float* v, int64_t xi_stride, float* scratch) {
  const int64_t tw = b.tiles_w, half = tw + 2, len = 2 * half;
  float* padded = scratch;
  float* rows = scratch + len;        // row q's even half at rows + 2 q half, odd half after it
  float* tmp = rows + 12 * half;      // (d B)[q][s] of tile tx at tmp[(6 q + s) * tw + tx]
  for (int64_t r = 0; r < b.rows; ++r) {
    const int64_t ty = b.first_row + r;
    for (int q = 0; q < 6; ++q)
      split_padded_row(b, plane, 2 * ty - b.pad_h + q, 2, half, padded, rows + 2 * q * half);
    for (int q = 0; q < 6; ++q) {
      const float* __restrict e = rows + 2 * q * half;
      const float* __restrict o = e + half;
      float* __restrict t = tmp + 6 * q * tw;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        const Six c = bt6(e[tx], o[tx], e[tx + 1], o[tx + 1], e[tx + 2], o[tx + 2]);
        t[tx] = c.v0, t[tw + tx] = c.v1, t[2 * tw + tx] = c.v2;
        t[3 * tw + tx] = c.v3, t[4 * tw + tx] = c.v4, t[5 * tw + tx] = c.v5;
      }
    }
    bt_columns(tmp, tw, v + r * tw, xi_stride);
  }
}

void output_transform25(const WinogradBlock& b, const float* m, int64_t xi_stride, float bias,
                        const float* residual_plane, bool relu, float* y_plane, float* scratch) {
  const int64_t tw = b.tiles_w;
  float* __restrict ys = scratch;             // output (2ty + a, 2tx + c) of tile tx at ys[(2 a + c) * tw + tx]
  float* __restrict row = scratch + 4 * tw;   // one output row, 2 * tw wide
  float* __restrict tmp = scratch + 6 * tw;   // (A^T m)[a][j] of tile tx at tmp[(6 a + j) * tw + tx]
  for (int64_t r = 0; r < b.rows; ++r) {
    const int64_t ty = b.first_row + r;
    const float* __restrict mr = m + r * tw;
    for (int j = 0; j < 6; ++j) {
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        const float m0 = mr[j * xi_stride + tx], m1 = mr[(6 + j) * xi_stride + tx], m2 = mr[(12 + j) * xi_stride + tx];
        const float m3 = mr[(18 + j) * xi_stride + tx], m4 = mr[(24 + j) * xi_stride + tx];
        const float m5 = mr[(30 + j) * xi_stride + tx];
        tmp[j * tw + tx] = at6_first(m0, m1, m2, m3, m4);
        tmp[(6 + j) * tw + tx] = at6_second(m1, m2, m3, m4, m5);
      }
    }
    for (int a = 0; a < 2; ++a) {
      const float* __restrict t = tmp + 6 * a * tw;
      float* __restrict ya = ys + 2 * a * tw;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        ya[tx] = at6_first(t[tx], t[tw + tx], t[2 * tw + tx], t[3 * tw + tx], t[4 * tw + tx]);
        ya[tw + tx] = at6_second(t[tw + tx], t[2 * tw + tx], t[3 * tw + tx], t[4 * tw + tx], t[5 * tw + tx]);
      }
    }
    for (int a = 0; a < 2; ++a) {
      const int64_t oy = 2 * ty + a;
      if (oy >= b.out_h) break;
      const float* __restrict ya = ys + 2 * a * tw;
#pragma omp simd
      for (int64_t tx = 0; tx < tw; ++tx) {
        row[2 * tx] = ya[tx];
        row[2 * tx + 1] = ya[tw + tx];
      }
      store_output_row(row, b.out_w, bias, residual_plane ? residual_plane + oy * b.out_w : nullptr, relu,
                       y_plane + oy * b.out_w);
    }
  }
}

// ---- The weight transform U = G g G^T, made at every FP32 forward from the plain kernels (WinogradSource in
// conv2d_winograd.h), one row panel of MR output channels at a time, vectorised across the panel's MR rows: the
// source holds each input channel's taps as [r * r][MR], and U_xi's panel holds each input channel's MR values
// contiguously, so every load and store is MR consecutive floats.
//
// F(2x2, 3x3): G = [1 0 0; 1/2 1/2 1/2; 1/2 -1/2 1/2; 0 0 1], the same float operations in the same order as
// winograd_pack_weights (so the same U bit for bit, and exact on small integers).
inline Four g4(float k0, float k1, float k2) {
  return {k0, 0.5f * (k0 + k1 + k2), 0.5f * (k0 - k1 + k2), k2};
}
// The six points 0, 1, -1, 2, -2 and infinity with Lavin and Gray's scales 1/4, -1/6, -1/6, 1/24, 1/24, 1
// (F(4x4, 3x3) and F(2x2, 5x5); winograd_pack_weights' pack_weights_six_points computes the same G in double).
inline Six g6(float k0, float k1, float k2) {
  const float e = k0 + k2, f = k0 + 4.0f * k2, o = 2.0f * k1;
  return {0.25f * k0, (-1.0f / 6) * (e + k1), (-1.0f / 6) * (e - k1), (1.0f / 24) * (f + o), (1.0f / 24) * (f - o),
          k2};
}
inline Six g6(float k0, float k1, float k2, float k3, float k4) {
  const float e = k0 + k2 + k4, o = k1 + k3, e2 = k0 + 4.0f * k2 + 16.0f * k4, o2 = 2.0f * k1 + 8.0f * k3;
  return {0.25f * k0, (-1.0f / 6) * (e + o), (-1.0f / 6) * (e - o), (1.0f / 24) * (e2 + o2), (1.0f / 24) * (e2 - o2),
          k4};
}
inline float pick(const Four& v, int i) { return i == 0 ? v.v0 : i == 1 ? v.v1 : i == 2 ? v.v2 : v.v3; }
inline float pick(const Six& v, int i) {
  return i == 0 ? v.v0 : i == 1 ? v.v1 : i == 2 ? v.v2 : i == 3 ? v.v3 : i == 4 ? v.v4 : v.v5;
}

// src [count][9][MR] -> u[xi * xi_stride + c * MR + lane], xi = 4 i + j.
template <int MR>
void weight_transform2_mr(const float* src, int64_t count, float* u, int64_t xi_stride) {
  for (int64_t c = 0; c < count; ++c) {
    const float* __restrict k = src + c * 9 * MR;
    float* __restrict o = u + c * MR;
#pragma omp simd
    for (int l = 0; l < MR; ++l) {
      const Four a = g4(k[l], k[3 * MR + l], k[6 * MR + l]);           // column 0 of G g
      const Four b = g4(k[MR + l], k[4 * MR + l], k[7 * MR + l]);      // column 1
      const Four d = g4(k[2 * MR + l], k[5 * MR + l], k[8 * MR + l]);  // column 2
      for (int i = 0; i < 4; ++i) {
        const Four r = g4(pick(a, i), pick(b, i), pick(d, i));
        o[(4 * i) * xi_stride + l] = r.v0, o[(4 * i + 1) * xi_stride + l] = r.v1;
        o[(4 * i + 2) * xi_stride + l] = r.v2, o[(4 * i + 3) * xi_stride + l] = r.v3;
      }
    }
  }
}

// src [count][9][MR] -> the 36 U_xi of F(4x4, 3x3), xi = 6 i + j.
template <int MR>
void weight_transform4_mr(const float* src, int64_t count, float* u, int64_t xi_stride) {
  for (int64_t c = 0; c < count; ++c) {
    const float* __restrict k = src + c * 9 * MR;
    float* __restrict o = u + c * MR;
#pragma omp simd
    for (int l = 0; l < MR; ++l) {
      const Six a = g6(k[l], k[3 * MR + l], k[6 * MR + l]);
      const Six b = g6(k[MR + l], k[4 * MR + l], k[7 * MR + l]);
      const Six d = g6(k[2 * MR + l], k[5 * MR + l], k[8 * MR + l]);
      for (int i = 0; i < 6; ++i) {
        const Six r = g6(pick(a, i), pick(b, i), pick(d, i));
        float* __restrict row = o + 6 * i * xi_stride + l;
        row[0] = r.v0, row[xi_stride] = r.v1, row[2 * xi_stride] = r.v2;
        row[3 * xi_stride] = r.v3, row[4 * xi_stride] = r.v4, row[5 * xi_stride] = r.v5;
      }
    }
  }
}

// src [count][25][MR] -> the 36 U_xi of F(2x2, 5x5). Two passes through `stage` ([6][5][MR], L1): the 30 values
// of G g and the 25 taps at once would not fit the registers.
template <int MR>
void weight_transform25_mr(const float* src, int64_t count, float* u, int64_t xi_stride) {
  alignas(64) float stage[6 * 5 * MR];
  for (int64_t c = 0; c < count; ++c) {
    const float* __restrict k = src + c * 25 * MR;
    float* __restrict h = stage;
    for (int s = 0; s < 5; ++s) {
#pragma omp simd
      for (int l = 0; l < MR; ++l) {
        const Six col = g6(k[s * MR + l], k[(5 + s) * MR + l], k[(10 + s) * MR + l], k[(15 + s) * MR + l],
                           k[(20 + s) * MR + l]);
        h[s * MR + l] = col.v0, h[(5 + s) * MR + l] = col.v1, h[(10 + s) * MR + l] = col.v2;
        h[(15 + s) * MR + l] = col.v3, h[(20 + s) * MR + l] = col.v4, h[(25 + s) * MR + l] = col.v5;
      }
    }
    float* __restrict o = u + c * MR;
    for (int i = 0; i < 6; ++i) {
      const float* __restrict hi = h + 5 * i * MR;
#pragma omp simd
      for (int l = 0; l < MR; ++l) {
        const Six r = g6(hi[l], hi[MR + l], hi[2 * MR + l], hi[3 * MR + l], hi[4 * MR + l]);
        float* __restrict row = o + 6 * i * xi_stride + l;
        row[0] = r.v0, row[xi_stride] = r.v1, row[2 * xi_stride] = r.v2;
        row[3 * xi_stride] = r.v3, row[4 * xi_stride] = r.v4, row[5 * xi_stride] = r.v5;
      }
    }
  }
}

#if defined(__AVX512F__)
// AVX-512, MR = 14: the same arithmetic on whole registers, 14 of 16 lanes (GCC leaves the plain loops above
// scalar at a trip count of 14: an F(2x2) panel took 225 cycles per input channel, now about 35, most of it
// the 16 stores of 56 bytes, which mostly straddle two cache lines). F(2x2) stores all 16 lanes except for a
// block's last input channel (ResNet-152 lean, one thread, three alternating pairs: 128.0-129.7 against
// 128.3-133.9 ms storing 14).
struct Four512 {
  __m512 v0, v1, v2, v3;
};
struct Six512 {
  __m512 v0, v1, v2, v3, v4, v5;
};
inline Four512 g4(__m512 k0, __m512 k1, __m512 k2) {
  const __m512 half = _mm512_set1_ps(0.5f);
  return {k0, _mm512_mul_ps(half, _mm512_add_ps(_mm512_add_ps(k0, k1), k2)),
          _mm512_mul_ps(half, _mm512_add_ps(_mm512_sub_ps(k0, k1), k2)), k2};
}
inline Six512 six512(__m512 v0, __m512 e, __m512 o, __m512 e2, __m512 o2, __m512 last) {
  const __m512 sixth = _mm512_set1_ps(-1.0f / 6), twentyfourth = _mm512_set1_ps(1.0f / 24);
  return {_mm512_mul_ps(_mm512_set1_ps(0.25f), v0), _mm512_mul_ps(sixth, _mm512_add_ps(e, o)),
          _mm512_mul_ps(sixth, _mm512_sub_ps(e, o)),   _mm512_mul_ps(twentyfourth, _mm512_add_ps(e2, o2)),
          _mm512_mul_ps(twentyfourth, _mm512_sub_ps(e2, o2)), last};
}
inline Six512 g6(__m512 k0, __m512 k1, __m512 k2) {
  const __m512 e = _mm512_add_ps(k0, k2), e2 = _mm512_fmadd_ps(_mm512_set1_ps(4.0f), k2, k0);
  return six512(k0, e, k1, e2, _mm512_mul_ps(_mm512_set1_ps(2.0f), k1), k2);
}
inline Six512 g6(__m512 k0, __m512 k1, __m512 k2, __m512 k3, __m512 k4) {
  const __m512 e = _mm512_add_ps(_mm512_add_ps(k0, k2), k4), o = _mm512_add_ps(k1, k3);
  const __m512 e2 = _mm512_fmadd_ps(_mm512_set1_ps(16.0f), k4, _mm512_fmadd_ps(_mm512_set1_ps(4.0f), k2, k0));
  const __m512 o2 = _mm512_fmadd_ps(_mm512_set1_ps(8.0f), k3, _mm512_mul_ps(_mm512_set1_ps(2.0f), k1));
  return six512(k0, e, o, e2, o2, k4);
}
constexpr __mmask16 kRows14 = 0x3FFF;
inline void store4(float* o, int64_t stride, const Four512& r, __mmask16 lanes) {
  _mm512_mask_storeu_ps(o, lanes, r.v0), _mm512_mask_storeu_ps(o + stride, lanes, r.v1);
  _mm512_mask_storeu_ps(o + 2 * stride, lanes, r.v2), _mm512_mask_storeu_ps(o + 3 * stride, lanes, r.v3);
}
inline void store6(float* o, int64_t stride, const Six512& r) {
  _mm512_mask_storeu_ps(o, kRows14, r.v0), _mm512_mask_storeu_ps(o + stride, kRows14, r.v1);
  _mm512_mask_storeu_ps(o + 2 * stride, kRows14, r.v2), _mm512_mask_storeu_ps(o + 3 * stride, kRows14, r.v3);
  _mm512_mask_storeu_ps(o + 4 * stride, kRows14, r.v4), _mm512_mask_storeu_ps(o + 5 * stride, kRows14, r.v5);
}

template <>
void weight_transform2_mr<14>(const float* src, int64_t count, float* u, int64_t xi_stride) {
  for (int64_t c = 0; c < count; ++c) {
    const float* k = src + c * 9 * 14;
    __m512 t[9];
    for (int q = 0; q < 9; ++q) t[q] = _mm512_maskz_loadu_ps(kRows14, k + q * 14);
    const Four512 a = g4(t[0], t[3], t[6]), b = g4(t[1], t[4], t[7]), d = g4(t[2], t[5], t[8]);
    float* o = u + c * 14;
    // Lanes 14 and 15 land on the next input channel's first two rows, written next; not past the last one.
    const __mmask16 lanes = c + 1 < count ? __mmask16(0xFFFF) : kRows14;
    store4(o, xi_stride, g4(a.v0, b.v0, d.v0), lanes);
    store4(o + 4 * xi_stride, xi_stride, g4(a.v1, b.v1, d.v1), lanes);
    store4(o + 8 * xi_stride, xi_stride, g4(a.v2, b.v2, d.v2), lanes);
    store4(o + 12 * xi_stride, xi_stride, g4(a.v3, b.v3, d.v3), lanes);
  }
}

template <>
void weight_transform4_mr<14>(const float* src, int64_t count, float* u, int64_t xi_stride) {
  for (int64_t c = 0; c < count; ++c) {
    const float* k = src + c * 9 * 14;
    __m512 t[9];
    for (int q = 0; q < 9; ++q) t[q] = _mm512_maskz_loadu_ps(kRows14, k + q * 14);
    const Six512 a = g6(t[0], t[3], t[6]), b = g6(t[1], t[4], t[7]), d = g6(t[2], t[5], t[8]);
    float* o = u + c * 14;
    store6(o, xi_stride, g6(a.v0, b.v0, d.v0));
    store6(o + 6 * xi_stride, xi_stride, g6(a.v1, b.v1, d.v1));
    store6(o + 12 * xi_stride, xi_stride, g6(a.v2, b.v2, d.v2));
    store6(o + 18 * xi_stride, xi_stride, g6(a.v3, b.v3, d.v3));
    store6(o + 24 * xi_stride, xi_stride, g6(a.v4, b.v4, d.v4));
    store6(o + 30 * xi_stride, xi_stride, g6(a.v5, b.v5, d.v5));
  }
}

template <>
void weight_transform25_mr<14>(const float* src, int64_t count, float* u, int64_t xi_stride) {
  for (int64_t c = 0; c < count; ++c) {
    const float* k = src + c * 25 * 14;
    __m512 h[6][5];  // G g: row i, column s
    for (int s = 0; s < 5; ++s) {
      const Six512 col = g6(_mm512_maskz_loadu_ps(kRows14, k + s * 14), _mm512_maskz_loadu_ps(kRows14, k + (5 + s) * 14),
                            _mm512_maskz_loadu_ps(kRows14, k + (10 + s) * 14),
                            _mm512_maskz_loadu_ps(kRows14, k + (15 + s) * 14),
                            _mm512_maskz_loadu_ps(kRows14, k + (20 + s) * 14));
      h[0][s] = col.v0, h[1][s] = col.v1, h[2][s] = col.v2, h[3][s] = col.v3, h[4][s] = col.v4, h[5][s] = col.v5;
    }
    float* o = u + c * 14;
    for (int i = 0; i < 6; ++i) store6(o + 6 * i * xi_stride, xi_stride, g6(h[i][0], h[i][1], h[i][2], h[i][3], h[i][4]));
  }
}
#endif

// The three above for the micro-kernels' MR (14 AVX-512, 6 AVX2, 4 scalar); `kind` 2 = F(2x2, 3x3), 4 = F(4x4, 3x3),
// 25 = F(2x2, 5x5).
template <int MR>
void weight_transform_mr(int kind, const float* src, int64_t count, float* u, int64_t xi_stride) {
  if (kind == 2) return weight_transform2_mr<MR>(src, count, u, xi_stride);
  if (kind == 4) return weight_transform4_mr<MR>(src, count, u, xi_stride);
  weight_transform25_mr<MR>(src, count, u, xi_stride);
}
void weight_transform(int kind, int mr, const float* src, int64_t count, float* u, int64_t xi_stride) {
  switch (mr) {
    case 14: return weight_transform_mr<14>(kind, src, count, u, xi_stride);
    case 6: return weight_transform_mr<6>(kind, src, count, u, xi_stride);
    case 4: return weight_transform_mr<4>(kind, src, count, u, xi_stride);
    default: throw std::logic_error("winograd: no weight transform for a micro-kernel of " + std::to_string(mr) + " rows");
  }
}

}  // namespace
}  // namespace omniloc::kernels::winograd_detail
