// AVX2 rows of the INT8 linear layer: 8 weights at a time sign-extended to int32 and converted to FP32, one FMA
// per image of the batch; the last in % 8 weights of a row one by one.
#include <immintrin.h>

#include <cstring>

#include "engine/kernels/linear_int8.h"
#include "engine/kernels/linear_rows.h"

namespace omniloc::kernels::linear_int8_detail {
namespace {

inline __m256 widen(const int8_t* p) {
  int64_t eight;
  std::memcpy(&eight, p, sizeof eight);
  return _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_cvtsi64_si128(eight)));
}

float hsum(__m256 v) {
  __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  s = _mm_add_ss(s, _mm_movehdup_ps(s));
  return _mm_cvtss_f32(s);
}

template <int B>
void rows_batch(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const float* x, float* y, int64_t ldy) {
  const int64_t full = in / 8 * 8;
  for (int64_t j = j0; j < j1; ++j) {
    const int8_t* row = q + j * in;
    __m256 acc[B], acc2[B];
    for (int b = 0; b < B; ++b) acc[b] = acc2[b] = _mm256_setzero_ps();
    int64_t k = 0;
    for (; k + 16 <= full; k += 16) {
      const __m256 w0 = widen(row + k), w1 = widen(row + k + 8);
      for (int b = 0; b < B; ++b) {
        acc[b] = _mm256_fmadd_ps(w0, _mm256_loadu_ps(x + b * in + k), acc[b]);
        acc2[b] = _mm256_fmadd_ps(w1, _mm256_loadu_ps(x + b * in + k + 8), acc2[b]);
      }
    }
    for (; k < full; k += 8) {
      const __m256 w0 = widen(row + k);
      for (int b = 0; b < B; ++b) acc[b] = _mm256_fmadd_ps(w0, _mm256_loadu_ps(x + b * in + k), acc[b]);
    }
    for (int b = 0; b < B; ++b) {
      float s = hsum(_mm256_add_ps(acc[b], acc2[b]));
      for (int64_t t = full; t < in; ++t) s += x[b * in + t] * static_cast<float>(row[t]);
      y[b * ldy + j] = s;
    }
  }
}

void rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch, float* y,
          int64_t ldy) {
  linear_rows_detail::with_batch(batch, [&](auto b) { rows_batch<decltype(b)::value>(q, in, j0, j1, x, y, ldy); });
}

}  // namespace

RowsFn avx2_rows() { return rows; }

}  // namespace omniloc::kernels::linear_int8_detail
