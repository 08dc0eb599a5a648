// AVX-512 micro-kernel: a 14 x 32 tile of C in 28 zmm accumulators (14 rows x 2 vectors of 16 floats). Per
// step p: two loads of the B micro-panel row, 14 broadcasts of A (folded into the FMA as {1to16} memory
// operands), 28 FMAs. 28 accumulators + 2 B registers + 1 broadcast fit the 32 zmm registers, and 28
// independent FMA chains cover Zen 5's 2 FMA pipes x 4-cycle latency several times over.
#include <immintrin.h>

#include "engine/kernels/gemm_microkernel.h"

namespace omniloc::kernels::gemm_detail {
namespace avx512 {
namespace {

constexpr int kMr = 14, kNr = 32;

inline __m512 finish(const TileStore& s, __m512 acc, const float* c, __mmask16 mask, float row_bias,
                     const float* col_bias) {
  __m512 v = _mm512_mul_ps(_mm512_set1_ps(s.alpha), acc);
  if (s.beta != 0.0f) v = _mm512_fmadd_ps(_mm512_set1_ps(s.beta), _mm512_maskz_loadu_ps(mask, c), v);
  if (s.row_bias) v = _mm512_add_ps(v, _mm512_set1_ps(row_bias));
  if (col_bias) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, col_bias));
  if (s.relu) v = _mm512_max_ps(_mm512_setzero_ps(), v);  // second operand returned on NaN: NaN stays NaN
  return v;
}

void tile_14x32(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr,
                const TileStore& s) {
  __m512 c0[kMr], c1[kMr];
#pragma GCC unroll 14
  for (int i = 0; i < kMr; ++i) c0[i] = c1[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < kc; ++p) {
    _mm_prefetch(reinterpret_cast<const char*>(b + 8 * kNr), _MM_HINT_T0);
    const __m512 b0 = _mm512_load_ps(b);
    const __m512 b1 = _mm512_load_ps(b + 16);
#pragma GCC unroll 14
    for (int i = 0; i < kMr; ++i) {
      const __m512 av = _mm512_set1_ps(a[i]);
      c0[i] = _mm512_fmadd_ps(av, b0, c0[i]);
      c1[i] = _mm512_fmadd_ps(av, b1, c1[i]);
    }
    a += kMr;
    b += kNr;
  }
  const __mmask16 m0 = nr >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << nr) - 1u);
  const __mmask16 m1 = nr >= 32 ? __mmask16(0xFFFF) : nr <= 16 ? __mmask16(0) : __mmask16((1u << (nr - 16)) - 1u);
  const float* cb = s.col_bias;
#pragma GCC unroll 14
  for (int i = 0; i < kMr; ++i) {
    if (i >= mr) break;
    float* row = c + i * ldc;
    const float rb = s.row_bias ? s.row_bias[i] : 0.0f;
    _mm512_mask_storeu_ps(row, m0, finish(s, c0[i], row, m0, rb, cb));
    if (m1) _mm512_mask_storeu_ps(row + 16, m1, finish(s, c1[i], row + 16, m1, rb, cb ? cb + 16 : nullptr));
  }
}

}  // namespace
}  // namespace avx512

const MicroKernel& avx512_micro_kernel() {
  // A block 14*24 x 384 floats = 516 KiB of the 1 MiB L2; B micro-panel 384 x 32 floats = 48 KiB streams
  // through L1 (tuned by bench, see docs/gemm.md).
  static const MicroKernel k{avx512::kMr, avx512::kNr, BlockSizes{.mc = 14 * 24, .kc = 384, .nc = 4096},
                             avx512::tile_14x32};
  return k;
}

}  // namespace omniloc::kernels::gemm_detail
