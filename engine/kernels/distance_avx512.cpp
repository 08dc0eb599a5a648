// AVX-512 squared distance (distance.h): the 16 lanes as two vectors of 8 doubles, the tail masked (masked-off
// lanes read 0 - 0, whose square adds +0 and changes no lane), the fold as the reference's.
// GCC contracts a multiply and an add into an FMA (-ffp-contract=fast, its default) even between intrinsics,
// once this file's ISA flags offer FMA: that would round each term once instead of twice and break the one
// order of operations distance.h promises.
#pragma GCC optimize("fp-contract=off")
#include <immintrin.h>

#include "engine/kernels/distance.h"

namespace omniloc::kernels::distance_detail {
namespace {

__m512d term(__m256 a, __m256 b) {
  const __m512d d = _mm512_sub_pd(_mm512_cvtps_pd(a), _mm512_cvtps_pd(b));
  return _mm512_mul_pd(d, d);
}

double squared_distance(const float* a, const float* b, int64_t n) {
  __m512d lo = _mm512_setzero_pd(), hi = _mm512_setzero_pd();  // lanes 0-7 and 8-15
  int64_t k = 0;
  for (; k + kLanes <= n; k += kLanes) {
    lo = _mm512_add_pd(lo, term(_mm256_loadu_ps(a + k), _mm256_loadu_ps(b + k)));
    hi = _mm512_add_pd(hi, term(_mm256_loadu_ps(a + k + 8), _mm256_loadu_ps(b + k + 8)));
  }
  if (k < n) {
    const unsigned rest = static_cast<unsigned>(n - k);
    const __mmask8 m_lo = static_cast<__mmask8>(rest >= 8 ? 0xFF : (1u << rest) - 1);
    const __mmask8 m_hi = static_cast<__mmask8>(rest > 8 ? (1u << (rest - 8)) - 1 : 0);
    lo = _mm512_add_pd(lo, term(_mm256_maskz_loadu_ps(m_lo, a + k), _mm256_maskz_loadu_ps(m_lo, b + k)));
    hi = _mm512_add_pd(hi, term(_mm256_maskz_loadu_ps(m_hi, a + k + 8), _mm256_maskz_loadu_ps(m_hi, b + k + 8)));
  }
  alignas(64) double acc[8];
  _mm512_store_pd(acc, _mm512_add_pd(lo, hi));  // j += j + 8
  for (int width = 4; width > 0; width /= 2)
    for (int j = 0; j < width; ++j) acc[j] += acc[j + width];
  return acc[0];
}

}  // namespace

SquaredDistanceFn squared_distance_avx512() { return squared_distance; }

}  // namespace omniloc::kernels::distance_detail
