// The weight gradient of a 3x3 stride-1 convolution through Winograd F(2x2, 3x3) (training; conv2d.h
// conv_winograd_training). The forward is y_t = A^T [ sum_ci U[co][ci] .* V_t[ci] ] A per 2x2 output tile t,
// with U = G w G^T and V_t = B^T d_t B, so
//   dL/dU[co][ci] = sum over images and tiles of Z_t[co] .* V_t[ci],   Z_t = A gy_t A^T (4x4 from the 2x2 grad),
//   dL/dw[co][ci] = G^T dL/dU[co][ci] G,
// 16 GEMMs dU_xi [Cout, Cin] = Z_xi [Cout, T] x V_xi^T [T, Cin] over the T tiles of a chunk of images, with 16
// multiplies per tile and channel pair where the im2col GEMM has 36 (2.25x fewer). V is the forward's own input
// transform; outputs past the map's edge (half-used tiles) have no gradient, so their Z is zero.
//
// Exactness: Z's and V's entries are sums and differences of the inputs, G's are 0, 1 and 1/2: on small
// integers every value is exact and the result equals the reference bit for bit
// (tests/engine/test_conv2d_winograd.cpp).
#include <omp.h>

#include <algorithm>
#include <stdexcept>

#include "engine/balanced_range.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {

// Z = A gy A^T for one output channel of one image: the 2x2 gradient of tile t (zero past the map's edge)
// spread over the 4x4 positions, z[xi * xi_stride + t]. A^T = [1 1 1 0; 0 1 -1 -1] (the output transform's).
// A row of tiles at a time, its two gradient rows split into even and odd columns first, so the 16 outputs
// are 16 contiguous runs over the row's tiles (vectorised; one output at a time with bounds checks per
// element was 18 % of the weight gradient's time).
void gradient_transform(const float* gy_plane, int64_t out_h, int64_t out_w, int64_t tiles_h, int64_t tiles_w,
                        float* z, int64_t xi_stride, float* scratch) {
  float* __restrict e0 = scratch;  // row 2ty: even columns, odd columns; row 2ty + 1 the same
  float* __restrict o0 = e0 + tiles_w;
  float* __restrict e1 = o0 + tiles_w;
  float* __restrict o1 = e1 + tiles_w;
  for (int64_t ty = 0; ty < tiles_h; ++ty) {
    for (int a = 0; a < 2; ++a) {
      float* __restrict even = a == 0 ? e0 : e1;
      float* __restrict odd = a == 0 ? o0 : o1;
      const int64_t oy = 2 * ty + a;
      if (oy >= out_h) {
        for (int64_t tx = 0; tx < tiles_w; ++tx) even[tx] = odd[tx] = 0.0f;
        continue;
      }
      const float* row = gy_plane + oy * out_w;
      const int64_t full = out_w / 2;  // tiles whose two columns are both inside the map
#pragma omp simd
      for (int64_t tx = 0; tx < full; ++tx) {
        even[tx] = row[2 * tx];
        odd[tx] = row[2 * tx + 1];
      }
      if (full < tiles_w) even[full] = row[2 * full], odd[full] = 0.0f;  // an odd width: half a tile
    }
    float* __restrict zr = z + ty * tiles_w;
#pragma omp simd
    for (int64_t tx = 0; tx < tiles_w; ++tx) {
      // Rows: h[i][c] = sum_a A^T[a][i] g[a][c]; then columns the same way.
      const float h[4][2] = {{e0[tx], o0[tx]},
                             {e0[tx] + e1[tx], o0[tx] + o1[tx]},
                             {e0[tx] - e1[tx], o0[tx] - o1[tx]},
                             {-e1[tx], -o1[tx]}};
      for (int i = 0; i < 4; ++i) {
        zr[(4 * i + 0) * xi_stride + tx] = h[i][0];
        zr[(4 * i + 1) * xi_stride + tx] = h[i][0] + h[i][1];
        zr[(4 * i + 2) * xi_stride + tx] = h[i][0] - h[i][1];
        zr[(4 * i + 3) * xi_stride + tx] = -h[i][1];
      }
    }
  }
}

// dw (3x3) = G^T du G for one channel pair, du the 16 values du[xi * xi_stride].
// G = [1 0 0; 1/2 1/2 1/2; 1/2 -1/2 1/2; 0 0 1].
void kernel_gradient_transform(const float* du, int64_t xi_stride, float* dw) {
  float d[4][4];
  for (int xi = 0; xi < 16; ++xi) d[xi / 4][xi % 4] = du[xi * xi_stride];
  // Rows: r[p][j] = sum_i G[i][p] d[i][j].
  float r[3][4];
  for (int j = 0; j < 4; ++j) {
    r[0][j] = d[0][j] + 0.5f * (d[1][j] + d[2][j]);
    r[1][j] = 0.5f * (d[1][j] - d[2][j]);
    r[2][j] = 0.5f * (d[1][j] + d[2][j]) + d[3][j];
  }
  for (int p = 0; p < 3; ++p) {
    dw[3 * p + 0] = r[p][0] + 0.5f * (r[p][1] + r[p][2]);
    dw[3 * p + 1] = 0.5f * (r[p][1] - r[p][2]);
    dw[3 * p + 2] = 0.5f * (r[p][1] + r[p][2]) + r[p][3];
  }
}

}  // namespace

void winograd_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w,
                              int64_t chunk_floats) {
  if (!winograd_supports(g))
    throw std::invalid_argument("winograd_backward_weight: not a 3x3 stride-1 layer: " + g.to_string());
  const int64_t cin = g.in_channels, cout = g.out_channels, out_h = g.out_h(), out_w = g.out_w();
  const int64_t tiles_h = (out_h + 1) / 2, tiles_w = (out_w + 1) / 2, tiles = tiles_h * tiles_w;
  // Images per chunk: V and Z of a chunk ([16][Cin][T] and [16][Cout][T]) within chunk_floats, at least one.
  const int64_t per_image = 16 * (cin + cout) * tiles;
  const int64_t images = std::clamp<int64_t>(chunk_floats / per_image, 1, g.batch);
  const int64_t t_max = images * tiles;
  const int64_t v_stride = winograd_matrix_stride(cin * t_max), z_stride = winograd_matrix_stride(cout * t_max);
  const int64_t du_stride = winograd_matrix_stride(cout * cin);
  static thread_local ScratchBuffer v_scratch, z_scratch, du_scratch;
  float* v = v_scratch.get(16 * v_stride);
  float* z = z_scratch.get(16 * z_stride);
  float* du = du_scratch.get(16 * du_stride);

  const WinogradTransforms transforms = winograd_transforms();
  const WinogradBlock whole = winograd_block(g, tiles_h, 1, 0);  // every tile row of an image
  const int64_t transform_floats = winograd_transform_scratch(whole);
  const int threads = omp_in_parallel() ? 1 : std::max(1, num_threads());
  const int64_t in_plane = g.in_h * g.in_w, out_plane = out_h * out_w;

  for (int64_t n0 = 0; n0 < g.batch; n0 += images) {
    const int64_t nb = std::min(images, g.batch - n0), t_count = nb * tiles;
    // V_xi [Cin][T] and Z_xi [Cout][T] for the chunk, tile (image i, t) at column i * tiles + t; an item is
    // up to kChannelsPerItem channels of one image (one channel each made claiming an item a few per cent).
    {
      constexpr int64_t kChannelsPerItem = 16;
      const int64_t per_image = (cin + cout + kChannelsPerItem - 1) / kChannelsPerItem;
      BalancedRange range(nb * per_image, threads);
#pragma omp parallel num_threads(threads) if (threads > 1)
      {
        static thread_local ScratchBuffer transform_scratch;
        float* tmp = transform_scratch.get(std::max(transform_floats, 4 * tiles_w));
        range.run(omp_get_thread_num(), [&](int64_t item) {
          const int64_t image = item / per_image, c0 = item % per_image * kChannelsPerItem;
          for (int64_t c = c0; c < std::min(c0 + kChannelsPerItem, cin + cout); ++c) {
            if (c < cin)
              transforms.input(whole, x + ((n0 + image) * cin + c) * in_plane, v + c * t_count + image * tiles,
                               v_stride, tmp);
            else
              gradient_transform(grad_y + ((n0 + image) * cout + (c - cin)) * out_plane, out_h, out_w, tiles_h,
                                 tiles_w, z + (c - cin) * t_count + image * tiles, z_stride, tmp);
          }
        });
      }
    }
    // dU_xi (+)= Z_xi V_xi^T, one position per item, each GEMM on one thread.
    const float beta = n0 == 0 ? 0.0f : 1.0f;
    BalancedRange positions(16, threads);
#pragma omp parallel num_threads(threads) if (threads > 1)
    positions.run(omp_get_thread_num(), [&](int64_t xi) {
      sgemm({.m = cout, .n = cin, .k = t_count, .trans_a = false, .trans_b = true, .lda = t_count, .ldb = t_count,
             .ldc = cin},
            1.0f, z + xi * z_stride, v + xi * v_stride, beta, du + xi * du_stride);
    });
  }
  BalancedRange rows(cout, threads);
#pragma omp parallel num_threads(threads) if (threads > 1)
  rows.run(omp_get_thread_num(), [&](int64_t co) {
    for (int64_t ci = 0; ci < cin; ++ci) kernel_gradient_transform(du + co * cin + ci, du_stride, grad_w + (co * cin + ci) * 9);
  });
}

}  // namespace omniloc::kernels
