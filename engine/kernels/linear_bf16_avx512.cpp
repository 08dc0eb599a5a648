// AVX-512 rows of the BF16 linear layer: 16 weights at a time widened to FP32 (a bfloat16 is the high half of
// a float: zero-extend, shift left 16), one FMA per image of the batch, so each weight is loaded once per call.
#include <immintrin.h>

#include "engine/kernels/linear_bf16.h"
#include "engine/kernels/linear_rows.h"

namespace omniloc::kernels::linear_bf16_detail {
namespace {

inline __m512 widen(__m256i bits) { return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(bits), 16)); }

template <int B>
void rows_batch(const uint16_t* w, int64_t in, int64_t j0, int64_t j1, const float* x, float* y, int64_t ldy) {
  const int64_t full = in / 16 * 16;
  const __mmask16 tail = static_cast<__mmask16>((1u << (in - full)) - 1u);
  for (int64_t j = j0; j < j1; ++j) {
    const uint16_t* row = w + j * in;
    __m512 acc[B], acc2[B];
    for (int b = 0; b < B; ++b) acc[b] = acc2[b] = _mm512_setzero_ps();
    int64_t k = 0;
    // Two chains per image: an FMA's latency is 4 cycles, and batch 1 would otherwise wait on one chain.
    for (; k + 32 <= full; k += 32) {
      linear_rows_detail::prefetch_line(row, 2 * (in + k));  // the next row's same line
      const __m512 w0 = widen(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(row + k)));
      const __m512 w1 = widen(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(row + k + 16)));
      for (int b = 0; b < B; ++b) {
        acc[b] = _mm512_fmadd_ps(w0, _mm512_loadu_ps(x + b * in + k), acc[b]);
        acc2[b] = _mm512_fmadd_ps(w1, _mm512_loadu_ps(x + b * in + k + 16), acc2[b]);
      }
    }
    for (; k < full; k += 16) {
      const __m512 w0 = widen(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(row + k)));
      for (int b = 0; b < B; ++b) acc[b] = _mm512_fmadd_ps(w0, _mm512_loadu_ps(x + b * in + k), acc[b]);
    }
    if (tail) {
      const __m512 w0 = widen(_mm256_maskz_loadu_epi16(tail, row + k));
      for (int b = 0; b < B; ++b) acc[b] = _mm512_fmadd_ps(w0, _mm512_maskz_loadu_ps(tail, x + b * in + k), acc[b]);
    }
    for (int b = 0; b < B; ++b) y[b * ldy + j] = _mm512_reduce_add_ps(_mm512_add_ps(acc[b], acc2[b]));
  }
}

void rows(const uint16_t* w, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch, float* y,
          int64_t ldy) {
  linear_rows_detail::with_batch(batch, [&](auto b) { rows_batch<decltype(b)::value>(w, in, j0, j1, x, y, ldy); });
}

}  // namespace

RowsFn avx512_rows() { return rows; }

}  // namespace omniloc::kernels::linear_bf16_detail
