// The Winograd F(2x2, 3x3) input and output transforms as plain loops over a row of tiles, written so the
// compiler vectorises them along the tiles with each ISA's flags (conv2d_winograd.cpp, _avx2.cpp,
// _avx512.cpp include this once each, inside their own namespace). Tile (ty, tx) covers outputs
// [2ty, 2ty + 2) x [2tx, 2tx + 2) and reads inputs [2ty - pad_h, 2ty - pad_h + 4) x [2tx - pad_w, ...).
//
//   B^T = [1  0 -1  0]      A^T = [1  1  1  0]
//         [0  1  1  0]            [0  1 -1 -1]
//         [0 -1  1  0]
//         [0  1  0 -1]
#pragma once

#include <algorithm>
#include <cstring>

#include "engine/kernels/conv2d_winograd.h"

// The anonymous namespace gives each including translation unit (one per ISA) its own copy: the same inline
// function compiled with different flags must not be merged by the linker.
namespace omniloc::kernels::winograd_detail {
namespace {

// Input row iy of the plane, zero-padded, split into even and odd padded columns: padded column q holds
// input column q - pad_w, so tile tx's four columns are even[tx], odd[tx], even[tx + 1], odd[tx + 1].
void split_padded_row(const WinogradBlock& b, const float* plane, int64_t iy, float* padded, float* even,
                             float* odd) {
  const int64_t half = b.tiles_w + 1, len = 2 * half;
  if (iy < 0 || iy >= b.in_h) {
    std::memset(even, 0, sizeof(float) * half);
    std::memset(odd, 0, sizeof(float) * half);
    return;
  }
  const float* row = plane + iy * b.in_w;
  const int64_t lead = std::min(b.pad_w, len), copy = std::clamp<int64_t>(b.in_w, 0, len - lead);
  std::memset(padded, 0, sizeof(float) * lead);
  std::memcpy(padded + lead, row, sizeof(float) * copy);
  std::memset(padded + lead + copy, 0, sizeof(float) * (len - lead - copy));
  for (int64_t k = 0; k < half; ++k) {
    even[k] = padded[2 * k];
    odd[k] = padded[2 * k + 1];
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
    for (int q = 0; q < 4; ++q) split_padded_row(b, plane, 2 * ty - b.pad_h + q, padded, ev[q], od[q]);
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
      float* __restrict out = y_plane + oy * b.out_w;
      const int64_t wo = b.out_w;
      if (residual_plane) {
        const float* __restrict res = residual_plane + oy * b.out_w;
        for (int64_t ox = 0; ox < wo; ++ox) out[ox] = (row[ox] + bias) + res[ox];
      } else {
        for (int64_t ox = 0; ox < wo; ++ox) out[ox] = row[ox] + bias;
      }
      if (relu)
        for (int64_t ox = 0; ox < wo; ++ox) out[ox] = out[ox] > 0.0f ? out[ox] : 0.0f;
    }
  }
}

}  // namespace
}  // namespace omniloc::kernels::winograd_detail
