// AVX2 squared distance (distance.h): the 16 lanes as four vectors of 4 doubles, the tail masked (masked-off
// lanes read 0 - 0, whose square adds +0 and changes no lane), the fold as the reference's.
// GCC contracts a multiply and an add into an FMA (-ffp-contract=fast, its default) even between intrinsics,
// once this file's ISA flags offer FMA: that would round each term once instead of twice and break the one
// order of operations distance.h promises.
#pragma GCC optimize("fp-contract=off")
#include <immintrin.h>

#include "engine/kernels/distance.h"

namespace omniloc::kernels::distance_detail {
namespace {

__m256d term(__m128 a, __m128 b) {
  const __m256d d = _mm256_sub_pd(_mm256_cvtps_pd(a), _mm256_cvtps_pd(b));
  return _mm256_mul_pd(d, d);
}

// The first `count` (0..4) of four lanes.
__m128i first_lanes(int64_t count) {
  return _mm_cmpgt_epi32(_mm_set1_epi32(static_cast<int>(count)), _mm_setr_epi32(0, 1, 2, 3));
}

double squared_distance(const float* a, const float* b, int64_t n) {
  __m256d acc[4] = {_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd()};
  int64_t k = 0;
  for (; k + kLanes <= n; k += kLanes)
    for (int q = 0; q < 4; ++q)
      acc[q] = _mm256_add_pd(acc[q], term(_mm_loadu_ps(a + k + 4 * q), _mm_loadu_ps(b + k + 4 * q)));
  for (int q = 0; q < 4 && k + 4 * q < n; ++q) {
    const __m128i m = first_lanes(n - k - 4 * q);
    acc[q] = _mm256_add_pd(acc[q], term(_mm_maskload_ps(a + k + 4 * q, m), _mm_maskload_ps(b + k + 4 * q, m)));
  }
  alignas(32) double lanes[16];
  for (int q = 0; q < 4; ++q) _mm256_store_pd(lanes + 4 * q, acc[q]);
  for (int width = kLanes / 2; width > 0; width /= 2)
    for (int j = 0; j < width; ++j) lanes[j] += lanes[j + width];
  return lanes[0];
}

}  // namespace

SquaredDistanceFn squared_distance_avx2() { return squared_distance; }

}  // namespace omniloc::kernels::distance_detail
