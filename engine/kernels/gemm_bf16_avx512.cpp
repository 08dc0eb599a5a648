// AVX512_BF16 micro-kernel: a 14 x 32 tile of C in 28 zmm accumulators, as the FP32 kernel, but each step
// consumes two K values: VDPBF16PS multiplies a broadcast A pair by 16 B pairs and adds both products to each
// FP32 lane. Per step: two B loads, 14 broadcasts, 28 VDPBF16PS = 896 multiply-adds (the FP32 kernel's 448).
#include <immintrin.h>

#include "engine/kernels/gemm_bf16_microkernel.h"
#include "engine/kernels/gemm_store_avx512.h"

namespace omniloc::kernels::gemm_bf16_detail {
namespace avx512 {
namespace {

using gemm_detail::TileStore;
constexpr int kNv = kNr / 16;

// The general store (gemm_store_avx512.h) for clipped tiles, beta != 0, column bias or SiLU, out of line: inlined
// into tile() its branches and temporaries leave GCC 12 short of zmm registers, and it spills accumulators inside
// the K loop.
template <int kRows, bool kSilu>
[[gnu::noinline]] void store_tile(__m512 (&acc)[kRows][kNv], float* c, int64_t ldc, int mr, int nr,
                                  const TileStore& s) {
  gemm_detail::store_tile_avx512<kRows, kNv, kSilu>(acc, c, ldc, mr, nr, s);
}

// The first kRows rows of the MR-row panels (A's pairs are still MR apart): the last row panel of an M that is not
// a multiple of 14 (Cout 32 = 14 + 14 + 4, 64 = 4 x 14 + 8) then does not multiply its zero-padded rows.
template <int kRows>
void tile_rows(int64_t kp, const uint32_t* a, const uint32_t* b, float* c, int64_t ldc, int mr, int nr,
               const TileStore& s, bool silu) {
  __m512 acc[kRows][kNv];
#pragma GCC unroll 16
  for (int i = 0; i < kRows; ++i) {
#pragma GCC unroll 4
    for (int v = 0; v < kNv; ++v) acc[i][v] = _mm512_setzero_ps();
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + kNr - 1), _MM_HINT_T0);
  }
#pragma GCC unroll 2
  for (int64_t p = 0; p < kp; ++p) {
    _mm_prefetch(reinterpret_cast<const char*>(b + 16 * kNr), _MM_HINT_T0);
    // A 64 steps (3.5 KiB) ahead: the late 1x1 layers' weights come from memory, used for only 64 columns
    // (EfficientNetV2-L's 4x16 maps); 16 steps ahead left them 6-10 % slower (2304 x 384 x 64, 50 layers' weights).
    _mm_prefetch(reinterpret_cast<const char*>(a + 64 * kMr), _MM_HINT_T0);
    __m512bh bv[kNv];
#pragma GCC unroll 4
    for (int v = 0; v < kNv; ++v) bv[v] = (__m512bh)_mm512_load_si512(b + 16 * v);
#pragma GCC unroll 16
    for (int i = 0; i < kRows; ++i) {
      const __m512bh av = (__m512bh)_mm512_set1_epi32(static_cast<int>(a[i]));
#pragma GCC unroll 4
      for (int v = 0; v < kNv; ++v) acc[i][v] = _mm512_dpbf16_ps(acc[i][v], av, bv[v]);
    }
    a += kMr;
    b += kNr;
  }
  // Full tiles without beta, column bias or SiLU (the Winograd products, most convolution tiles): the same
  // operations as finish_avx512 in the same order, inline, on a local copy of the store (so C's stores cannot
  // alias its fields and force them to be reloaded for every vector). A tile at 16 K pairs: 110 -> 70 ns.
  if (!silu && mr == kRows && nr == kNr && s.beta == 0.0f && !s.col_bias) {
    const TileStore st = s;
    const __m512 alpha = _mm512_set1_ps(st.alpha);
#pragma GCC unroll 16
    for (int i = 0; i < kRows; ++i) {
      const __m512 rb = st.row_bias ? _mm512_set1_ps(st.row_bias[i]) : _mm512_setzero_ps();
#pragma GCC unroll 4
      for (int v = 0; v < kNv; ++v) {
        __m512 x = _mm512_mul_ps(alpha, acc[i][v]);
        if (st.row_bias) x = _mm512_add_ps(x, rb);
        if (st.residual) x = _mm512_add_ps(x, _mm512_loadu_ps(st.residual + i * st.ldr + 16 * v));
        if (st.relu)  // a blend on x < 0: NaN stays NaN, as torch.relu
          x = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(x, _mm512_setzero_ps(), _CMP_LT_OQ), x, _mm512_setzero_ps());
        _mm512_storeu_ps(c + i * ldc + 16 * v, x);
      }
    }
    return;
  }
  // A copy for the out-of-line store, so that only this path puts the accumulators in memory.
  __m512 out[kRows][kNv];
#pragma GCC unroll 16
  for (int i = 0; i < kRows; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < kNv; ++v) out[i][v] = acc[i][v];
  if (silu) store_tile<kRows, true>(out, c, ldc, mr, nr, s);
  else store_tile<kRows, false>(out, c, ldc, mr, nr, s);
}

void tile(int64_t kp, const uint32_t* a, const uint32_t* b, float* c, int64_t ldc, int mr, int nr,
          const TileStore& s, bool silu) {
  if (mr <= 4) tile_rows<4>(kp, a, b, c, ldc, mr, nr, s, silu);
  else if (mr <= 8) tile_rows<8>(kp, a, b, c, ldc, mr, nr, s, silu);
  else tile_rows<kMr>(kp, a, b, c, ldc, mr, nr, s, silu);
}

// Rows 2q and 2q+1 of the FP32 panel, 16 columns at a time: VCVTNE2PS2BF16 rounds both (row 2q into the low
// 16 bfloat16, row 2q+1 into the high 16), then VPERMW interleaves them column by column into pairs.
void convert_b(const float* src, int64_t kc, uint32_t* dst) {
  alignas(64) static constexpr uint16_t kInterleave[32] = {0, 16, 1, 17, 2,  18, 3,  19, 4,  20, 5,  21, 6,  22, 7,  23,
                                                           8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31};
  const __m512i idx = _mm512_load_si512(kInterleave);
  for (int64_t p = 0; p < kc; p += 2, src += 2 * kNr, dst += kNr) {
    const bool pair = p + 1 < kc;
#pragma GCC unroll 4
    for (int v = 0; v < kNv; ++v) {
      const __m512 lo = _mm512_loadu_ps(src + 16 * v);
      const __m512 hi = pair ? _mm512_loadu_ps(src + kNr + 16 * v) : _mm512_setzero_ps();
      const __m512i both = (__m512i)_mm512_cvtne2ps_pbh(hi, lo);
      _mm512_store_si512(dst + 16 * v, _mm512_permutexvar_epi16(idx, both));
    }
  }
}

// As convert_b, reading the matrix rows in place (masked past `live` columns: no over-read, zeros there).
void convert_rows(const float* src, int64_t ld, int64_t kc, int live, uint32_t* dst) {
  alignas(64) static constexpr uint16_t kInterleave[32] = {0, 16, 1, 17, 2,  18, 3,  19, 4,  20, 5,  21, 6,  22, 7,  23,
                                                           8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31};
  const __m512i idx = _mm512_load_si512(kInterleave);
  __mmask16 mask[kNv];
  for (int v = 0; v < kNv; ++v) {
    const int n = live - 16 * v;
    mask[v] = n >= 16 ? __mmask16(0xFFFF) : n <= 0 ? __mmask16(0) : __mmask16((1u << n) - 1u);
  }
  for (int64_t p = 0; p < kc; p += 2, src += 2 * ld, dst += kNr) {
    const bool pair = p + 1 < kc;
#pragma GCC unroll 4
    for (int v = 0; v < kNv; ++v) {
      const __m512 lo = _mm512_maskz_loadu_ps(mask[v], src + 16 * v);
      const __m512 hi = pair ? _mm512_maskz_loadu_ps(mask[v], src + ld + 16 * v) : _mm512_setzero_ps();
      const __m512i both = (__m512i)_mm512_cvtne2ps_pbh(hi, lo);
      _mm512_store_si512(dst + 16 * v, _mm512_permutexvar_epi16(idx, both));
    }
  }
}

}  // namespace
}  // namespace avx512

const Bf16MicroKernel& bf16_avx512_micro_kernel() {
  static const Bf16MicroKernel k{avx512::tile, avx512::convert_b, avx512::convert_rows};
  return k;
}

}  // namespace omniloc::kernels::gemm_bf16_detail
