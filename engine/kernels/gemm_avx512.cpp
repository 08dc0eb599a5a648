// AVX-512 micro-kernel: a 14 x 32 tile of C in 28 zmm accumulators (14 rows x 2 vectors of 16 floats). Per
// step p: two loads of the B micro-panel row, 14 broadcasts of A, 28 FMAs. Partial tiles use masked loads and
// stores (masked-off lanes never fault, so no scratch tile is needed). 28 accumulators + 2 B registers + 1 broadcast fit the 32 zmm registers, and 28
// independent FMA chains cover Zen 5's 2 FMA pipes x 4-cycle latency several times over.
#include <immintrin.h>

#include "engine/kernels/gemm_microkernel.h"

namespace omniloc::kernels::gemm_detail {
namespace avx512 {
namespace {

// 14 x 32 measured within noise of 6 x 64, 8 x 48 and 12 x 32 at 1024^3 (docs/gemm.md).
constexpr int kMr = 14, kNv = 2, kNr = 16 * kNv;

inline __m512 finish(const TileStore& s, __m512 acc, const float* c, __mmask16 mask, float row_bias,
                     const float* col_bias, const float* residual) {
  __m512 v = _mm512_mul_ps(_mm512_set1_ps(s.alpha), acc);
  if (s.beta != 0.0f) v = _mm512_fmadd_ps(_mm512_set1_ps(s.beta), _mm512_maskz_loadu_ps(mask, c), v);
  if (s.row_bias) v = _mm512_add_ps(v, _mm512_set1_ps(row_bias));
  if (col_bias) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, col_bias));
  if (residual) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, residual));
  // relu as a blend on v < 0 (false for NaN, so NaN stays NaN, as torch.relu)
  if (s.relu) v = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(v, _mm512_setzero_ps(), _CMP_LT_OQ), v, _mm512_setzero_ps());
  return v;
}

// An MR x (16*NV) tile: MR rows of NV zmm accumulators.
template <int MR, int NV>
void tile(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr, const TileStore& s) {
  constexpr int NR = 16 * NV;
  __m512 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_setzero_ps();
    // The C tile is only touched after the K loop: start its (strided, likely missing) lines now.
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + NR - 1), _MM_HINT_T0);
  }
#pragma GCC unroll 2
  for (int64_t p = 0; p < kc; ++p) {
    // Both micro-panels stream from L2 with KC = 1024: 16 steps (~200 cycles) ahead hides its latency.
    _mm_prefetch(reinterpret_cast<const char*>(b + 16 * NR), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(a + 16 * MR), _MM_HINT_T0);
    __m512 bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) bv[v] = _mm512_load_ps(b + 16 * v);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m512 av = _mm512_set1_ps(a[i]);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_fmadd_ps(av, bv[v], acc[i][v]);
    }
    a += MR;
    b += NR;
  }
  __mmask16 mask[NV];
#pragma GCC unroll 4
  for (int v = 0; v < NV; ++v) {
    const int live = nr - 16 * v;
    mask[v] = live >= 16 ? __mmask16(0xFFFF) : live <= 0 ? __mmask16(0) : __mmask16((1u << live) - 1u);
  }
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
    if (i >= mr) break;
    float* row = c + i * ldc;
    const float rb = s.row_bias ? s.row_bias[i] : 0.0f;
    const float* res = s.residual ? s.residual + i * s.ldr : nullptr;
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
      if (mask[v])
        _mm512_mask_storeu_ps(row + 16 * v, mask[v],
                              finish(s, acc[i][v], row + 16 * v, mask[v], rb, s.col_bias ? s.col_bias + 16 * v : nullptr,
                                     res ? res + 16 * v : nullptr));
  }
}

}  // namespace
}  // namespace avx512

const MicroKernel& avx512_micro_kernel() {
  // K blocks up to 1024 deep (one pass over C for K <= 1024), A block ~768 KiB of the 1 MiB L2 (182 rows at
  // KC 1024), B micro-panel 1024 x 32 floats = 128 KiB from L2, B panel up to 4 MiB in L3 (docs/gemm.md).
  static const MicroKernel k{avx512::kMr, avx512::kNr,
                             BlockSizes{.a_block_bytes = 768 << 10, .kc = 1024, .nc = 1024},
                             avx512::tile<avx512::kMr, avx512::kNv>};
  return k;
}

}  // namespace omniloc::kernels::gemm_detail
