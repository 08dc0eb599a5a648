// AVX2 rows of the W8A8 linear layer (linear_int8.h): weights and inputs sign-extended to 16 bits, VPMADDWD gives
// 8 int32 lanes of 2 products (exact), four of them add up one input group of 64, converted to FP32 and added in
// with the group's input scale. No unsigned trick here, so no offsets; the last partial group goes through a
// zero-padded copy of the row's end.
#include <immintrin.h>

#include <cstring>

#include "engine/kernels/linear_int8.h"
#include "engine/kernels/linear_rows.h"

namespace omniloc::kernels::linear_int8_detail {
namespace {

float hsum(__m256 v) {
  __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  s = _mm_add_ss(s, _mm_movehdup_ps(s));
  return _mm_cvtss_f32(s);
}

// 16 products of int8 pairs summed into 8 int32 lanes.
inline __m256i dot16(const int8_t* a, const int8_t* b) {
  const __m256i a16 = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(a)));
  const __m256i b16 = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(b)));
  return _mm256_madd_epi16(a16, b16);
}

template <int B>
void rows_batch(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, float* y,
                int64_t ldy) {
  const int64_t full = in / kInputGroup, groups = x.padded / kInputGroup;
  for (int64_t j = j0; j < j1; ++j) {
    const int8_t* row = q + j * in;
    alignas(32) int8_t last[kInputGroup] = {};
    if (full < groups) std::memcpy(last, row + full * kInputGroup, static_cast<size_t>(in - full * kInputGroup));
    __m256 acc[B];
    for (int b = 0; b < B; ++b) acc[b] = _mm256_setzero_ps();
    for (int64_t g = 0; g < groups; ++g) {
      linear_rows_detail::prefetch_line(row, in + g * kInputGroup);  // the next row's same line
      const int8_t* w = g < full ? row + g * kInputGroup : last;
      for (int b = 0; b < B; ++b) {
        const int8_t* p = x.p + b * x.padded + g * kInputGroup;
        const __m256i lanes = _mm256_add_epi32(_mm256_add_epi32(dot16(w, p), dot16(w + 16, p + 16)),
                                               _mm256_add_epi32(dot16(w + 32, p + 32), dot16(w + 48, p + 48)));
        acc[b] = _mm256_fmadd_ps(_mm256_cvtepi32_ps(lanes), _mm256_set1_ps(x.t[b * groups + g]), acc[b]);
      }
    }
    for (int b = 0; b < B; ++b) y[b * ldy + j] = hsum(acc[b]);
  }
}

void rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, int64_t batch, float* y,
          int64_t ldy) {
  linear_rows_detail::with_batch(batch, [&](auto b) { rows_batch<decltype(b)::value>(q, in, j0, j1, x, y, ldy); });
}

}  // namespace

RowsFn avx2_rows() { return rows; }

}  // namespace omniloc::kernels::linear_int8_detail
