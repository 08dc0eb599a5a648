// AVX2 + FMA micro-kernel: a 6 x 16 tile of C in 12 ymm accumulators (6 rows x 2 vectors of 8 floats); per
// step p two B loads, 6 broadcasts of A, 12 FMAs (12 + 2 + 1 of the 16 ymm registers). Partial tiles are
// computed in full, stored to a stack tile and merged element by element.
#include <immintrin.h>

#include "engine/kernels/gemm_microkernel.h"

namespace omniloc::kernels::gemm_detail {
namespace avx2 {
namespace {

constexpr int kMr = 6, kNr = 16;

inline __m256 finish(const TileStore& s, __m256 acc, const float* c, float row_bias, const float* col_bias,
                     const float* residual) {
  __m256 v = _mm256_mul_ps(_mm256_set1_ps(s.alpha), acc);
  if (s.beta != 0.0f) v = _mm256_fmadd_ps(_mm256_set1_ps(s.beta), _mm256_loadu_ps(c), v);
  if (s.row_bias) v = _mm256_add_ps(v, _mm256_set1_ps(row_bias));
  if (col_bias) v = _mm256_add_ps(v, _mm256_loadu_ps(col_bias));
  if (residual) v = _mm256_add_ps(v, _mm256_loadu_ps(residual));
  if (s.relu) v = _mm256_max_ps(_mm256_setzero_ps(), v);  // second operand returned on NaN: NaN stays NaN
  return v;
}

void tile_6x16(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr,
               const TileStore& s) {
  __m256 c0[kMr], c1[kMr];
#pragma GCC unroll 6
  for (int i = 0; i < kMr; ++i) c0[i] = c1[i] = _mm256_setzero_ps();
  for (int64_t p = 0; p < kc; ++p) {
    _mm_prefetch(reinterpret_cast<const char*>(b + 8 * kNr), _MM_HINT_T0);
    const __m256 b0 = _mm256_load_ps(b);
    const __m256 b1 = _mm256_load_ps(b + 8);
#pragma GCC unroll 6
    for (int i = 0; i < kMr; ++i) {
      const __m256 av = _mm256_broadcast_ss(a + i);
      c0[i] = _mm256_fmadd_ps(av, b0, c0[i]);
      c1[i] = _mm256_fmadd_ps(av, b1, c1[i]);
    }
    a += kMr;
    b += kNr;
  }
  if (mr == kMr && nr == kNr) {
#pragma GCC unroll 6
    for (int i = 0; i < kMr; ++i) {
      float* row = c + i * ldc;
      const float rb = s.row_bias ? s.row_bias[i] : 0.0f;
      const float* res = s.residual ? s.residual + i * s.ldr : nullptr;
      _mm256_storeu_ps(row, finish(s, c0[i], row, rb, s.col_bias, res));
      _mm256_storeu_ps(row + 8, finish(s, c1[i], row + 8, rb, s.col_bias ? s.col_bias + 8 : nullptr,
                                       res ? res + 8 : nullptr));
    }
    return;
  }
  alignas(32) float tile[kMr][kNr];
  for (int i = 0; i < kMr; ++i) {
    _mm256_store_ps(tile[i], c0[i]);
    _mm256_store_ps(tile[i] + 8, c1[i]);
  }
  for (int i = 0; i < mr; ++i)
    for (int j = 0; j < nr; ++j) {
      float& out = c[i * ldc + j];
      out = store_one(s, tile[i][j], s.beta != 0.0f ? out : 0.0f, i, j);
    }
}

}  // namespace
}  // namespace avx2

const MicroKernel& avx2_micro_kernel() {
  static const MicroKernel k{avx2::kMr, avx2::kNr, BlockSizes{.a_block_bytes = 256 << 10, .kc = 512, .nc = 4096}, avx2::tile_6x16};
  return k;
}

}  // namespace omniloc::kernels::gemm_detail
