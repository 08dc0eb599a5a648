// The AVX-512 micro-kernels' clipped tile store, shared by the FP32 (gemm_avx512.cpp) and BF16
// (gemm_bf16_avx512.cpp) kernels: C = act(alpha*acc + beta*C + biases + residual) on the live mr x nr part of
// an MR x 16*NV accumulator tile, masked loads and stores past nr (masked-off lanes never fault); act is the
// TileStore's ReLU, or with kSilu SiLU (silu_simd.h: the element-wise ops' vector SiLU, bit for bit). Include it
// only from *_avx512.cpp files: it is compiled with their flags, in an anonymous namespace so no other
// translation unit can link it.
#pragma once

#include <immintrin.h>

#include "engine/kernels/gemm_microkernel.h"
#include "engine/kernels/silu_simd.h"

namespace omniloc::kernels::gemm_detail {
namespace {

inline __m512 finish_avx512(const TileStore& s, __m512 acc, const float* c, __mmask16 mask, float row_bias,
                            const float* col_bias, const float* residual) {
  __m512 v = _mm512_mul_ps(_mm512_set1_ps(s.alpha), acc);
  if (s.beta != 0.0f) v = _mm512_fmadd_ps(_mm512_set1_ps(s.beta), _mm512_maskz_loadu_ps(mask, c), v);
  if (s.row_bias) v = _mm512_add_ps(v, _mm512_set1_ps(row_bias));
  if (col_bias) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, col_bias));
  if (residual) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, residual));
  // ReLU as a blend on v < 0 (false for NaN, so NaN stays NaN, as torch.relu)
  if (s.relu) v = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(v, _mm512_setzero_ps(), _CMP_LT_OQ), v, _mm512_setzero_ps());
  return v;
}

template <int MR, int NV, bool kSilu = false>
inline void store_tile_avx512(__m512 (&acc)[MR][NV], float* c, int64_t ldc, int mr, int nr, const TileStore& s) {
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
      if (mask[v]) {
        __m512 out = finish_avx512(s, acc[i][v], row + 16 * v, mask[v], rb,
                                   s.col_bias ? s.col_bias + 16 * v : nullptr, res ? res + 16 * v : nullptr);
        if constexpr (kSilu) out = silu_detail::silu(out);
        _mm512_mask_storeu_ps(row + 16 * v, mask[v], out);
      }
  }
}

}  // namespace
}  // namespace omniloc::kernels::gemm_detail
