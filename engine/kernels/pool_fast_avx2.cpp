// AVX2 bodies of the pooling fast paths: the 8-lane wrapper, then pool_simd.h.
#include <immintrin.h>

#include "engine/kernels/pool_fast.h"
#include "engine/kernels/pool_simd.h"

namespace omniloc::kernels::pool_detail {
namespace avx2 {
namespace {

struct Vec {
  using type = __m256;
  static constexpr int64_t kWidth = 8;
  static type load(const float* p) { return _mm256_loadu_ps(p); }
  static void store(float* p, type v) { _mm256_storeu_ps(p, v); }
  static type zero() { return _mm256_setzero_ps(); }
  static type add(type a, type b) { return _mm256_add_ps(a, b); }
  static float reduce_add(type a) {
    const __m128 s = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    const __m128 t = _mm_add_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_add_ss(t, _mm_movehdup_ps(t)));
  }
  // vmaxps(v, best) is (v > best) ? v : best, best on ties and on any NaN; then a NaN v replaces it.
  static type max_step(type best, type v) {
    return _mm256_blendv_ps(_mm256_max_ps(v, best), v, _mm256_cmp_ps(v, v, _CMP_UNORD_Q));
  }
  // {lo0 lo2 hi0 hi2 | lo4 lo6 hi4 hi6} from the in-lane shuffle, then the 64-bit pairs put in order.
  static type evens(const float* p) {
    const __m256 s = _mm256_shuffle_ps(_mm256_loadu_ps(p), _mm256_loadu_ps(p + 8), _MM_SHUFFLE(2, 0, 2, 0));
    return _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(s), _MM_SHUFFLE(3, 1, 2, 0)));
  }
  // The argmax path: int32 lanes, and the reference's step as an all-ones lane mask (v > best or v is NaN).
  using itype = __m256i;
  static itype lane_index(int64_t pos, int64_t stride) {
    const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    return _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(pos)),
                            _mm256_mullo_epi32(lanes, _mm256_set1_epi32(static_cast<int32_t>(stride))));
  }
  static type replaces(type best, type v) {
    return _mm256_or_ps(_mm256_cmp_ps(v, best, _CMP_GT_OQ), _mm256_cmp_ps(v, v, _CMP_UNORD_Q));
  }
  static type pick(type take, type v, type keep) { return _mm256_blendv_ps(keep, v, take); }
  static itype pick_index(type take, itype v, itype keep) {
    return _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(keep), _mm256_castsi256_ps(v), take));
  }
  static void store_index(int32_t* p, itype v) { _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), v); }
};

void accumulate_max(float* acc, const float* row, int64_t n) { pool_simd::accumulate_max<Vec>(acc, row, n); }
void max_pool_plane(const PoolGeometry& g, const float* in, float* out, int64_t width, int64_t padded_len,
                    float* scratch) {
  pool_simd::max_pool_plane<Vec>(g, in, out, width, padded_len, scratch);
}
float plane_sum(const float* x, int64_t n, int64_t* done) { return pool_simd::plane_sum<Vec>(x, n, done); }
void max_argmax_run(const PoolGeometry& g, const float* in, int64_t oh, int64_t ow0, int64_t ow1, float* y,
                    int32_t* argmax) {
  pool_simd::max_argmax_run<Vec>(g, in, oh, ow0, ow1, y, argmax);
}

}  // namespace
}  // namespace avx2

const PoolKernels& avx2_pool_kernels() {
  static const PoolKernels k{avx2::accumulate_max, avx2::max_pool_plane, avx2::plane_sum, avx2::max_argmax_run};
  return k;
}

}  // namespace omniloc::kernels::pool_detail
